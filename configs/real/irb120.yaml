# A template for the paper's physical rig: ABB IRB 120 (IRC5, RobotWare 6) with EGM and
# RWS, an ATI mini-40 on a Net F/T box, the vacuum valve on a digital output.
# Copy it, fill in the addresses (the <...> placeholders: until then the env refuses to
# connect and names the keys) and the calibrations of your rig; SI units unless a key says
# otherwise. It starts with `dry_run: true`: the env connects and observes (EGM feedback,
# F/T records, RWS states), never moves the robot or switches motors, RAPID or the vacuum.
# Set it false only after a dry run (README, "The real rig: a runbook").
#
# Controller side (RobotStudio / the teach pendant), once:
#   - UDPUC device "EGMsensor": remote address = this PC, remote port = egm.port;
#   - a RAPID program that runs EGMSetupUC ... \Pose, EGMActPose with the tool whose
#     TCP is the F/T sensor's tool frame and the correction frame = the egm_from_task
#     frame below, then EGMRunPose (position guidance) until stopped;
#   - the vacuum valve's output on vacuum_signal; operating mode AUTO for RWS control.
name: irb120
task: light
tilt_direction: cw
target_angle_deg: 60
dry_run: true
log_dir: outputs/real_logs

egm_from_task: [0.40, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0]   # calibrate: task frame in EGM's frame

egm:
  host: "<this PC's address on the controller's network>"   # not 0.0.0.0
  port: 6510
  controller_host: "<the controller's address>"            # EgmRobot accepted from it only (ABB: 192.168.125.1)
  realtime_priority: 10

netft:
  host: "<the Net F/T box's address>"                       # ATI's default: 192.168.1.1
  rdt_port: 49152
  local_host: "<this PC's address on the F/T box's network>"
  http_port: 80                   # counts per unit from /netftapi2.xml

rws:
  host: "<the controller's address>"
  version: 6                      # 6: HTTP + Digest ("Default User"); 7: HTTPS + Basic
  timeout: 2.0
  vacuum_signal: Local/DRV_1/DO_VACUUM

wrench:
  sensor_in_tool: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
  tool_mass: 0.04
  tool_com: [0.0, 0.0, 0.0175]
  average_samples: 10
  bias_mode: host
  bias_samples: 100

safety:
  workspace_min: [-0.10, -0.08, 0.02]
  workspace_max: [0.20, 0.08, 0.25]
  tilt_cone_deg: 75
  max_step_translation: 0.009
  max_step_rotation: 0.18
  max_cycle_translation: 0.001     # m per 4 ms: a full step (max_step_*) streams within the 40 ms window
  max_cycle_rotation: 0.02         # rad per 4 ms; lower both only with max_step_* (the env warns otherwise)
  force_hold: 20.0
  torque_hold: 0.8
  force_retreat: 30.0
  torque_retreat: 1.5
  egm_timeout: 0.1
  ft_timeout: 0.05

episode:
  approach_height: 0.02
  approach_speed: 0.01
  settle_time: 0.5
  bias_on_reset: true
  vacuum_on_close: "off"
  operator_prompt: true           # ask the operator to place the block between episodes
