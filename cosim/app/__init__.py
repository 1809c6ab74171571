"""The user commands, one place: `cli.py` (the `cosim` parser) and one module per task.

`commands.py` (run, batch, check, vehicle, search), `search.py` (the mission
against a vehicle by URL), `batch.py` (Monte Carlo), `compare.py` (methods on
the same seeds), `sniff.py`, `hil.py` (real autopilots; `hil_mission.py`, the
onboard mission beside a bridge). Nothing outside this package imports it.
"""
