"""cosim: a JSBSim co-simulation of a fixed-wing UAV locating WiFi devices, and the onboard software it proves.

Two worlds, and MAVLink bytes the only door between them:

- `onboard/`  flies on the companion computer; never imports `sim/`, `bridges/` or `app/`.
- `sim/`      the world: the aircraft, the radio, the ArduPlane-compatible MAVLink endpoint.
- `bridges/`  real autopilots (PX4 HIL, ArduPilot SITL JSON) flying the simulated airframe.
- `app/`      the user commands (`cosim run | batch | check | vehicle | search | sniff | hil`).

What joins the worlds sits here: `scenario.py` (YAML -> records), `world.py`
(records -> the simulation's parts), `cosim.py` (the lock-step loop) and
`endurance.py` (the pre-flight energy budget), `report.py` (the figures of
a run and of a batch). The records both worlds share
are `frames.py` (`Frame`) and `geo.py`; `errors.py`, `checks.py` and
`yamlpath.py` are small helpers every room may use.
"""

__version__ = "0.1.0"
