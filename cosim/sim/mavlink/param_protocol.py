"""The simulated ArduPlane's side of the MAVLink parameter protocol (`ParamProtocol`).

Split from endpoint.py, which hands every PARAM_* message here:
PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET over the ArduPlane
parameters the autopilot honours (`autopilot.params`) and the failsafe and fence
parameters (`failsafe_params.FailsafeParams`), all sent as REAL32.
As ArduPilot does, a PARAM_SET is answered with the value then in force (a
refused one also with a STATUSTEXT warning saying why).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.errors import UserError


class _Joined:
    """Several parameter tables (each with names / in / [] / set) served as one list."""

    def __init__(self, tables):
        self._tables = tuple(tables)

    def _table(self, name: str):
        for t in self._tables:
            if name in t:
                return t
        return None

    def names(self) -> list[str]:
        return [n for t in self._tables for n in t.names()]

    def __contains__(self, name: str) -> bool:
        return self._table(name) is not None

    def __getitem__(self, name: str) -> float:
        return self._table(name)[name]

    def set(self, name: str, value: float) -> float:
        return self._table(name).set(name, value)


class ParamProtocol:
    """Parameters of one MavlinkVehicle: `mav` its pymavlink MAVLink object, `autopilot` whose params
    are served, then the tables in `extra` (e.g. the FailsafeParams)."""

    def __init__(self, mav, autopilot, extra=()):
        self._mav = mav
        self._send = mav.send
        self.autopilot = autopilot
        self.params = _Joined((autopilot.params, *extra))

    def _param_value(self, name: str) -> None:
        params = self.params
        names = params.names()
        self._send(self._mav.param_value_encode(name.encode("ascii"), float(params[name]),
                                                mavlink2.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)))

    def handle(self, kind: str, msg) -> None:
        """One PARAM_* message."""
        params = self.params
        if kind == "PARAM_REQUEST_LIST":
            for name in params.names():
                self._param_value(name)
            return
        name = _param_id(msg.param_id)
        if kind == "PARAM_REQUEST_READ":
            names = params.names()
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    self._param_value(names[msg.param_index])
            elif name in params:
                self._param_value(name)
        elif kind == "PARAM_SET" and name in params:
            try:
                params.set(name, msg.param_value)
            except UserError as exc:
                self._send(self._mav.statustext_encode(mavlink2.MAV_SEVERITY_WARNING, str(exc)[:50].encode("ascii", "replace")))
            self._param_value(name)  # ArduPilot answers a PARAM_SET with the value now in force


def _param_id(raw) -> str:
    text = raw if isinstance(raw, str) else raw.decode("ascii", "replace")
    return text.rstrip("\x00")
