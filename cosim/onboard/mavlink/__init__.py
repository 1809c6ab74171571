"""The onboard command layer: MAVLink to the autopilot (pymavlink bytes), over any transport.

`link.py` (the `Link` API), `pending.py` (commands, missions and parameters
re-sent until acknowledged), `telemetry.py` (typed events on the vehicle's
clock), `transport.py` (in-memory lock-step pipe, UDP, TCP, serial), `tlog.py`.
Imports nothing of `radio/` or `locate/`.
"""
