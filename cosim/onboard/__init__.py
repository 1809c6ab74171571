"""What flies on the aircraft's companion computer; it never imports `cosim.sim`.

- `mavlink/`  the command layer: link, pending commands, telemetry, byte transports, tlog.
- `radio/`    where frames come from: sniffer interfaces, capture readers, the channel fit.
- `locate/`   where the phone is: the models, the acquisition, the planner, the stop rule.
  It speaks no MAVLink and reads no capture: it takes numbers and gives decisions.

At this level: `mission.py` (the loop that joins the three), `navfilter.py`
(the filterpy position filter), `energy.py` (the way home and the reserve) and
`battery_watch.py` (power, energy and whose pack, from the battery telemetry).
Each room may import the shared records (`cosim.frames`, `cosim.geo`,
`cosim.errors`); `mavlink/`, `radio/` and `locate/` never import each other.
"""
