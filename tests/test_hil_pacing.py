"""`cosim hil --speed`: the Pacer on a fake wall clock (the bridges' real-socket runs are in
test_px4_hil.py and test_ardupilot_json.py). No firmware, no sleeping."""

from __future__ import annotations

import math

import pytest

from cosim.bridges.pacing import MAX_LAG_S, MIN_SLEEP_S, Pacer, check_speed


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        assert s > 0
        self.now += s


def _run(pacer, clock, frames, rate_hz=250, work_s=1e-4, t0_s=0.0, stall_at=None, stall_s=0.0):
    """Frames at rate_hz, each costing work_s of wall time; returns [(sim s, wall s)] at each frame's send."""
    out = []
    for k in range(1, frames + 1):
        clock.now += work_s
        if k == stall_at:
            clock.now += stall_s
        t_s = t0_s + k / rate_hz
        pacer.pace(t_s)
        out.append((t_s, clock.now))
    return out


def test_free_running_never_sleeps():
    clock = FakeClock()
    pacer = Pacer(None, clock=clock, sleep=clock.sleep)
    sent = _run(pacer, clock, 1000)
    assert pacer.slept_s == 0.0 and sent[-1][1] - sent[0][1] == pytest.approx(999 * 1e-4)


@pytest.mark.parametrize("speed", [0.5, 1.0, 2.0, 7.0])
def test_simulated_time_never_outruns_speed_times_wall_time(speed):
    clock = FakeClock()
    pacer = Pacer(speed, clock=clock, sleep=clock.sleep)
    sent = _run(pacer, clock, 1000)
    t_a, w_a = sent[0]
    for t_s, w_s in sent[1:]:  # from the first frame on, every frame
        assert t_s - t_a <= speed * (w_s - w_a) + speed * MIN_SLEEP_S + 1e-9
    # and it is a pace, not a brake: the run takes about its simulated time / speed, no drift
    assert sent[-1][1] - w_a == pytest.approx((sent[-1][0] - t_a) / speed, abs=MIN_SLEEP_S + 1e-4)


def test_a_slow_peer_is_not_slowed_further():
    clock = FakeClock()
    pacer = Pacer(1.0, clock=clock, sleep=clock.sleep)
    _run(pacer, clock, 500, work_s=0.01)  # 10 ms per 4 ms frame: slower than real time already
    assert pacer.slept_s == 0.0


def test_after_a_stall_it_reanchors_instead_of_bursting():
    clock = FakeClock()
    speed = 2.0
    pacer = Pacer(speed, clock=clock, sleep=clock.sleep)
    sent = _run(pacer, clock, 1000, stall_at=400, stall_s=3.0)  # the machine stops for 3 s
    assert pacer.reanchored == 1
    t_s, w_s = sent[399]  # the first frame after the stall
    after = [(t - t_s, w - w_s) for t, w in sent[400:]]
    assert all(dt <= speed * dw + speed * MIN_SLEEP_S + 1e-9 for dt, dw in after)  # paced again at once
    t_a, w_a = sent[0]
    assert all(t - t_a <= speed * (w - w_a) + speed * MIN_SLEEP_S + 1e-9 for t, w in sent)  # the bound holds
    assert MAX_LAG_S < 3.0


def test_reset_takes_a_new_anchor_for_the_new_clock():
    clock = FakeClock()
    pacer = Pacer(1.0, clock=clock, sleep=clock.sleep)
    _run(pacer, clock, 250)  # 1 s
    pacer.reset()  # the autopilot restarted: its clock starts from 0 again
    slept = pacer.slept_s
    sent = _run(pacer, clock, 250)
    assert pacer.reanchored == 0
    assert sent[-1][1] - sent[0][1] == pytest.approx(249 / 250, abs=MIN_SLEEP_S + 1e-4)
    assert pacer.slept_s - slept == pytest.approx(249 / 250 - 249 * 1e-4, abs=MIN_SLEEP_S + 1e-4)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_a_speed_must_be_positive_and_finite(bad):
    with pytest.raises(ValueError, match="positive finite"):
        check_speed(bad)
    assert check_speed(None) is None and check_speed(3) == 3.0
