"""Real autopilots flying the simulated airframe: PX4's simulator MAVLink API and ArduPilot's SITL JSON.

`px4_hil.py`, `ardupilot_json.py` (the two protocols), `links.py` (TCP / UDP /
serial with lock-step polling), `pacing.py` (`--speed`: simulated time at most X x
wall time), `sensors.py` + `geomag.py` (the IMU,
barometer, magnetometer and GPS an autopilot expects), `mapping.py`
(actuator outputs to elevons), `world.py` (`HilWorld`: airframe + battery).
Simulation side: it may use `sim.flight`, never the onboard side.
"""
