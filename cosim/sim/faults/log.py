"""What the faults did, in the order they did it, for summary.json."""

from __future__ import annotations


class FaultLog:
    """Fired faults (`events`: onset and end, with vehicle time) and per-kind counters."""

    def __init__(self):
        self.events: list[dict] = []
        self.counts: dict[str, dict[str, int]] = {}

    def fired(self, t_s: float, kind: str, what: str) -> None:
        self.events.append({"t_s": round(t_s, 3), "kind": kind, "what": what})

    def count(self, kind: str, key: str, n: int = 1) -> None:
        c = self.counts.setdefault(kind, {})
        c[key] = c.get(key, 0) + n

    def summary(self) -> dict:
        return {"events": list(self.events), "counts": {k: dict(sorted(v.items())) for k, v in sorted(self.counts.items())}}


class Windows:
    """Which faults of a list are active (polled with the vehicle time); with a log, says once when each
    begins and ends."""

    def __init__(self, faults, log: FaultLog | None = None):
        self._faults = list(faults)
        self._log = log  # None: say nothing (another Windows over the same faults does)
        self._state = [0] * len(self._faults)  # 0 before, 1 active, 2 over

    def active(self, t_s: float) -> list:
        out = []
        for i, f in enumerate(self._faults):
            s = self._state[i]
            if s == 0 and t_s >= f.start_s:
                self._state[i] = s = 1
                if self._log is not None:
                    self._log.fired(t_s, f.kind, "began: " + f.describe())
            if s == 1 and t_s >= f.end_s:
                self._state[i] = s = 2
                if self._log is not None:
                    self._log.fired(t_s, f.kind, "ended")
            if s == 1:
                out.append(f)
        return out
