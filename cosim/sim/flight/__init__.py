"""The simulated aircraft: everything that makes it fly, and nothing that speaks MAVLink or radio.

`airframe.py` + `trim.py` + `units.py` (JSBSim eBee, SI at its boundary),
`atmosphere.py`, `battery.py`, `gps.py` (the receiver and the EKF's estimate),
`autopilot.py` with `modes.py`, `l1.py`, `tecs.py`, `attitude.py`,
`ap_params.py` (ArduPlane's loops and parameters), `vehicle.py` (airframe +
autopilot + battery) and `flight_card.py` (the measured performance).
"""
