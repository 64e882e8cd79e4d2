"""The joint stream: a fixed-rate runner around `PushRecoveryController` and the transports it talks over.

`runner.Runner` (start ramp, watchdog, escalation, stop, accounting), `transport.Transport` (newest state or
None; write a command), `inprocess.SimulatorTransport` (lock-step, deterministic), `udp` (our own binary
schema, `docs/stream.md`), `dds` (Unitree's `unitree_hg` over Cyclone DDS, the `[dds]` extra). The controller
side never imports the simulator; the robot side (`wbc-push sim-robot`) lives in `wbc_push.sim.robot_process`.
"""
