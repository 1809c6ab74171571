"""The position filter places frames better than the latest raw fix."""

import numpy as np

from cosim.onboard.navfilter import NavFilter

SPEED_MPS = 16.0


def _track(t_s):
    """A turning track at 16 m/s: straight legs and 60 m circles, at 80 m altitude.

    Heading rate switches between 0 and +-v/R every 20 s. Returns pos (k,3), vel (k,3).
    """
    dt = 0.005
    tt = np.arange(0.0, t_s[-1] + 1.0, dt)
    phase = (tt // 20).astype(int) % 3
    rate = np.select([phase == 0, phase == 1, phase == 2], [0.0, SPEED_MPS / 60.0, -SPEED_MPS / 60.0])
    heading = np.cumsum(rate) * dt
    vel = np.column_stack([SPEED_MPS * np.sin(heading), SPEED_MPS * np.cos(heading), np.zeros_like(tt)])
    pos = np.cumsum(vel, axis=0) * dt + np.array([500.0, 500.0, 80.0])
    pe = np.column_stack([np.interp(t_s, tt, pos[:, i]) for i in range(3)])
    ve = np.column_stack([np.interp(t_s, tt, vel[:, i]) for i in range(3)])
    return pe, ve


def _run(seed, duration_s=240.0):
    rng = np.random.default_rng(seed)
    t_fix = np.arange(0.0, duration_s, 0.2)  # 5 Hz
    p_fix, v_fix = _track(t_fix)
    z_p = p_fix + 2.5 * rng.standard_normal(p_fix.shape)  # GPS sigma 2.5 m
    z_v = v_fix + 0.3 * rng.standard_normal(v_fix.shape)
    t_frames = np.sort(rng.uniform(5.0, duration_s - 1.0, 400))
    p_true, _ = _track(t_frames)
    nf = NavFilter(pos_sigma_m=2.5, vel_sigma_mps=0.3)
    est, raw, smooth = [], [], []
    j = 0
    for k, t in enumerate(t_fix):
        nf.add_fix(t, z_p[k], z_v[k])
        nxt = t_fix[k + 1] if k + 1 < len(t_fix) else np.inf
        while j < len(t_frames) and t_frames[j] < nxt:  # frames heard before the next fix arrives
            est.append(nf.position_at(t_frames[j]))
            raw.append(z_p[k])
            j += 1
    for t in t_frames:
        smooth.append(nf.smoothed_position_at(t))
    def rms(a):
        return float(np.sqrt(np.mean(np.sum((np.array(a)[:, :2] - p_true[:, :2]) ** 2, axis=1))))
    return rms(est), rms(raw), rms(smooth), nf


def test_filter_beats_latest_raw_fix_at_frame_times():
    for seed in (1, 2):
        e_filt, e_raw, e_smooth, _ = _run(seed)
        # raw: 2.5 m noise per axis (3.5 m horizontal) + up to 0.2 s x 16 m/s of lag
        assert e_raw > 3.5
        # Measured over seeds 1-6: e_filt / e_raw 0.129-0.148 (e_filt 0.53-0.62 m), e_smooth /
        # e_filt 0.63-0.83. The bars leave the seed-to-seed spread (sd 0.007, 0.07) three times over.
        assert e_filt < 0.17 * e_raw and e_filt < 0.75, (e_filt, e_raw)
        assert e_smooth < 0.9 * e_filt, (e_smooth, e_filt)


def test_bad_fixes_are_rejected_and_counted():
    nf = NavFilter()
    assert nf.add_fix(1.0, [0, 0, 80], [16, 0, 0])
    assert not nf.add_fix(1.0, [3, 0, 80], [16, 0, 0])  # same time
    assert not nf.add_fix(0.5, [3, 0, 80], [16, 0, 0])  # backwards
    assert not nf.add_fix(1.2, [np.nan, 0, 80], [16, 0, 0])
    assert not nf.add_fix(float("inf"), [3, 0, 80], [16, 0, 0])
    assert not nf.add_fix(1.3, [3, 0], [16, 0, 0])  # wrong shape
    assert nf.rejected == {"time_not_increasing": 2, "non_finite": 3}
    assert nf.n_fixes == 1
    assert nf.position_at(float("nan")) is None


def test_position_between_fixes_follows_velocity():
    nf = NavFilter(pos_sigma_m=0.01, vel_sigma_mps=0.01)
    assert nf.position_at(0.0) is None  # no fix yet
    for k in range(10):
        t = 0.2 * k
        nf.add_fix(t, [16.0 * t, 0.0, 80.0], [16.0, 0.0, 0.0])
    p = nf.position_at(1.9)  # 0.1 s after the last fix
    assert abs(p[0] - 16.0 * 1.9) < 0.05 and abs(p[1]) < 0.05
    p_early = nf.position_at(1.1)  # between older fixes: from the fix at or before it
    assert abs(p_early[0] - 16.0 * 1.1) < 0.05
    assert np.allclose(nf.velocity_at(1.9), [16.0, 0.0, 0.0], atol=0.02)


def test_history_is_bounded():
    nf = NavFilter(max_history=50)
    for k in range(200):
        nf.add_fix(0.2 * k, [k, 0, 80], [5, 0, 0])
    assert nf.n_fixes == 50 and nf.smooth().shape == (50, 6)


def test_filtering_when_asked_equals_filtering_every_fix():
    """Fixes are filtered when a position is next asked for; asking after every fix or
    once at the end gives the same numbers, bit for bit."""
    rng = np.random.default_rng(3)
    t_fix = np.arange(0.0, 60.0, 0.2)
    p_fix, v_fix = _track(t_fix)
    z_p = p_fix + 2.5 * rng.standard_normal(p_fix.shape)
    z_v = v_fix + 0.3 * rng.standard_normal(v_fix.shape)
    eager, lazy = NavFilter(), NavFilter()
    for k, t in enumerate(t_fix):
        assert eager.add_fix(t, z_p[k], z_v[k]) and lazy.add_fix(t, z_p[k], z_v[k])
        eager.position_at(t)
    assert not lazy.add_fix(t_fix[-1], z_p[-1], z_v[-1])  # rejected before any filtering
    assert lazy.last_fix_t_s == eager.last_fix_t_s == t_fix[-1]
    for t in (0.1, 17.3, 59.9):
        assert np.array_equal(lazy.position_at(t), eager.position_at(t))
    assert np.array_equal(lazy.smooth(), eager.smooth())


def test_steady_state_steps_give_filterpys_full_steps_to_the_bit():
    # Once the covariance has settled (it depends on the fix spacing only), NavFilter steps
    # the state with a kept gain: the states and covariances must be exactly those of
    # filterpy's full predict / update on every fix, through a change of rate and back.
    from filterpy import kalman

    rng = np.random.default_rng(5)
    t_fix = np.concatenate([np.arange(0.0, 200.0, 0.2), np.arange(200.0, 260.0, 0.25), np.arange(260.0, 400.0, 0.2)])
    p_fix, v_fix = _track(t_fix)
    z = np.hstack([p_fix + 2.5 * rng.standard_normal(p_fix.shape), v_fix + 0.3 * rng.standard_normal(v_fix.shape)])
    nf = NavFilter(pos_sigma_m=2.5, vel_sigma_mps=0.3)
    for t, zk in zip(t_fix, z):
        nf.add_fix(t, zk[:3], zk[3:])
    assert nf.n_fixes == len(t_fix)
    assert nf._steady  # the kept-gain steps were taken
    x, P = z[0].copy(), nf.kf.R.copy()
    for k in range(1, len(t_fix)):
        dt = t_fix[k] - t_fix[k - 1]
        F, Q = nf._fq_cache[round(dt, 6)]
        x, P = kalman.predict(x, P, F, Q)
        x, P = kalman.update(x, P, z[k], nf.kf.R, nf.kf.H)
        assert np.array_equal(x, nf._xs[k]) and np.array_equal(P, nf._ps[k]), k
