"""The simulated aircraft as an ArduPlane-compatible MAVLink vehicle.

`endpoint.py` (`MavlinkVehicle`: streams, commands, the per-tick exchange;
`run_realtime` for ground stations), `mission_protocol.py` (upload, download,
guided items, MISSION_ITEM_REACHED), `param_protocol.py`. Wraps a
`sim.flight` vehicle; knows nothing of the radio.
"""
