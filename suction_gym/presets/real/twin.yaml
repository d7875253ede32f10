# The loopback digital twin of the paper's rig (scripts/twin.py serves it on 127.0.0.1):
# an IRB 120 on RobotWare 6 (EGM + RWS), an ATI mini-40 on a Net F/T box, a vacuum
# valve on a digital output. The same file configures the real env's drivers (every
# section but `twin`) and the twin (`twin`). SI units unless a key says otherwise.
#   python scripts/twin.py --config twin      # in one shell
#   gymnasium.make("suction_gym/BlockTiltReal-v0", config="twin")
name: twin
task: light
tilt_direction: cw
target_angle_deg: 60
dry_run: false
log_dir: null                     # e.g. outputs/real_logs: every datagram and RWS call, for replay

# pose of the task frame in EGM's frame: x y z (m), qw qx qy qz (here 90 deg about z)
egm_from_task: [0.35, -0.05, 0.12, 0.7071067811865476, 0.0, 0.0, 0.7071067811865476]

egm:
  host: 127.0.0.1
  port: 6510                      # the controller's UDPUC remote port
  realtime_priority: 10           # SCHED_FIFO for the EGM worker where allowed

netft:
  host: 127.0.0.1
  rdt_port: 49152                 # RDT records accepted from this address and port only
  local_host: 127.0.0.1
  http_port: 8081                 # /netftapi2.xml: counts per unit read from the box
  start_timeout: 2.0

rws:
  host: 127.0.0.1
  port: 8080
  version: 6                      # 6: HTTP + Digest; 7: HTTPS + Basic
  timeout: 2.0
  vacuum_signal: Local/DRV_1/DO_VACUUM

wrench:
  sensor_in_tool: [0.0, 0.0, 0.0, 0.9238795325112867, 0.0, 0.0, 0.3826834323650898]  # 45 deg about z
  tool_mass: 0.04                 # cup mount + lip below the sensor, kg
  tool_com: [0.0, 0.0, 0.017475]  # their centre of mass at rest, tool frame, m
  average_samples: 10
  bias_mode: host
  bias_samples: 50

safety:
  workspace_min: [-0.10, -0.08, 0.02]
  workspace_max: [0.20, 0.08, 0.25]
  tilt_cone_deg: 80
  max_step_translation: 0.009
  max_step_rotation: 0.18
  max_cycle_translation: 0.001     # m per 4 ms: a full step (max_step_*) streams within the 40 ms window
  max_cycle_rotation: 0.02         # rad per 4 ms; lower both only with max_step_* (the env warns otherwise)
  force_hold: 25.0
  torque_hold: 1.0
  force_retreat: 40.0
  torque_retreat: 2.0
  egm_timeout: 0.1
  ft_timeout: 0.05

episode:
  approach_height: 0.01
  approach_speed: 0.02
  settle_time: 0.2
  bias_on_reset: true             # bias above the block (the twin's box has an offset)
  vacuum_on_close: "off"
  reset_url: http://127.0.0.1:8080/twin/reset-scene

twin:
  host: 127.0.0.1
  rdt_rate: 1000
  sensor_offset: [0.35, -0.2, 0.5, 0.012, -0.008, 0.003]   # the box's zero offset, sensor frame
  counts_per_force: 1000000       # counts per N
  counts_per_torque: 1000         # counts per N mm
  force_unit: "N"
  torque_unit: "N-mm"
  robot_lag_cycles: 1
  motors_on: false
  rapid_running: false
  vacuum_on: true
  seed: 0
