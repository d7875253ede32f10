"""Wire drivers of the real rig, each speaking its device's own protocol (no ROS).

- :mod:`.egm`: ABB EGM client, a worker process answering the controller's 4 ms cycle
  (protobuf messages from :mod:`.egm_pb`, ``egm_subset.proto``; per-cycle math in
  :mod:`.egm_cycle`);
- :mod:`.netft`: ATI Net F/T, the RDT stream and ``/netftapi2.xml``;
- :mod:`.rws`: ABB Robot Web Services, RobotWare 6 and 7;
- :mod:`.netutil`: what they share (malformed datagrams, sequence numbers, receive time
  stamps, real-time scheduling, child processes).

The drivers know nothing of the task or the env: limits come in as plain values.
"""
