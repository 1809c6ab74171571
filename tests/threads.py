"""A test's helper thread whose failure reaches pytest (test only).

An exception raised in a plain threading.Thread ends that thread and is printed, but the
test goes on and may pass: `CheckedThread` keeps it, and `join_checked` raises it in the
test's own thread (and fails when the thread is still running after the timeout).
"""

from __future__ import annotations

import threading


class CheckedThread(threading.Thread):
    def __init__(self, target, *args, **kwargs):
        super().__init__(daemon=True)
        self._call = (target, args, kwargs)
        self.error: BaseException | None = None

    def run(self):
        target, args, kwargs = self._call
        try:
            target(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - kept for join_checked
            self.error = exc

    def join_checked(self, timeout_s: float) -> None:
        self.join(timeout_s)
        if self.is_alive():
            raise AssertionError(f"helper thread {self.name} still running after {timeout_s:g} s")
        if self.error is not None:
            raise self.error
