"""What a loiter would teach and what it would cost in waiting (onboard/locate/information.py).

Each quantity is checked at its limits, where the answer is known in closed
form: hypotheses no outcome can tell apart teach nothing, hypotheses every
outcome tells apart teach all there is; a circle where the phone cannot be
heard keeps the drone there for the whole wait, a loud one for one interval.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtr

from cosim.onboard.locate.information import (circle_points, expected_distance_reduction, expected_information,
                                              expected_variance_reduction,
                                              expected_wait, heard_fraction, pairwise_distances, predicted_power)
from cosim.onboard.locate.radio_model import RadioModel

MODEL = RadioModel()
UP_M = 80.0


def _distances(particles, centres, radii, scans=4.0, new_shadow=1.0):
    places = circle_points(centres, radii)
    beta = np.tile(np.array([[MODEL.p0_mean_db], [MODEL.exponent_mean]]), (1, len(particles)))
    mu = predicted_power(particles, beta, MODEL, places, UP_M)
    return pairwise_distances(mu, MODEL, np.full(len(centres), scans), np.full(places.shape[:2], new_shadow)), mu


def test_predicted_power_is_the_log_distance_law_at_each_place():
    particles = np.array([[0.0, 0.0], [300.0, 40.0]])
    centres, radii = np.array([[100.0, 0.0]]), np.array([60.0])
    _, mu = _distances(particles, centres, radii)
    places = circle_points(centres, radii)[0]
    for i, x in enumerate(particles):
        d = np.sqrt(((places - x) ** 2).sum(axis=1) + (UP_M - MODEL.phone_height_m) ** 2)
        np.testing.assert_allclose(mu[i, 0], MODEL.p0_mean_db - 10.0 * MODEL.exponent_mean * np.log10(d), atol=1e-9)


def test_a_loiter_over_one_phone_tells_it_from_a_far_one_and_teaches_nothing_between_two_far_ones():
    near, far_a, far_b = [500.0, 500.0], [5000.0, 5000.0], [5000.0, -5000.0]
    w = np.array([0.5, 0.5])
    d_told, _ = _distances(np.array([near, far_a]), np.array([near]), np.array([60.0]), new_shadow=0.0)
    d_blind, _ = _distances(np.array([far_a, far_b]), np.array([near]), np.array([60.0]))
    # told apart: the bound reaches log 2 nats, and the variance falls to nothing
    assert expected_information(d_told, w)[0] == pytest.approx(math.log(2.0), abs=1e-6)
    pts = np.array([near, far_a])
    var_now = float(w @ (pts**2).sum(axis=1) - (w @ pts) @ (w @ pts))
    assert expected_variance_reduction(d_told, w, pts)[0] == pytest.approx(var_now, rel=1e-6)
    # both far: silence either way, nothing learnt
    assert expected_information(d_blind, w)[0] == pytest.approx(0.0, abs=1e-6)
    assert expected_variance_reduction(d_blind, w, np.array([far_a, far_b]))[0] == pytest.approx(0.0, abs=1e-3)
    # the mean distance to the centre: half the gap between two equal hypotheses, all of it learnt
    gap = float(np.hypot(*(np.array(far_a) - np.array(near))))
    assert expected_distance_reduction(d_told, w, pts)[0] == pytest.approx(gap / 2.0, rel=1e-6)
    assert expected_distance_reduction(d_blind, w, np.array([far_a, far_b]))[0] == pytest.approx(0.0, abs=1e-3)


def test_the_distance_criterion_is_a_length_and_the_variance_an_area():
    # The same outcomes over a posterior twice the size: metres double, square metres quadruple,
    # so a far hypothesis of little weight counts for less under the distance.
    rng = np.random.default_rng(3)
    pts = rng.normal(0.0, 100.0, (12, 2))
    w = rng.dirichlet(np.ones(12))
    d = rng.uniform(0.0, 3.0, (2, 12, 12))
    d = (d + np.transpose(d, (0, 2, 1))) / 2.0
    d[:, np.arange(12), np.arange(12)] = 0.0
    np.testing.assert_allclose(expected_distance_reduction(d, w, 2.0 * pts), 2.0 * expected_distance_reduction(d, w, pts))
    np.testing.assert_allclose(expected_variance_reduction(d, w, 2.0 * pts), 4.0 * expected_variance_reduction(d, w, pts))
    assert (expected_distance_reduction(d, w, pts) > 0).all()


def test_shadowing_already_known_at_a_place_makes_its_reading_sharper():
    particles = np.array([[450.0, 500.0], [560.0, 500.0]])
    centres, radii = np.array([[500.0, 500.0]]), np.array([60.0])
    d_unknown, _ = _distances(particles, centres, radii, new_shadow=1.0)
    d_known, _ = _distances(particles, centres, radii, new_shadow=0.0)
    assert d_known[0, 0, 1] > 5.0 * d_unknown[0, 0, 1] > 0.0


def test_heard_fraction_follows_the_detection_curve():
    particles = np.array([[500.0, 500.0], [9000.0, 9000.0]])
    centres, radii = np.array([[500.0, 500.0], [520.0, 480.0]]), np.array([60.0, 150.0])
    places = circle_points(centres, radii)
    beta = np.tile(np.array([[MODEL.p0_mean_db], [MODEL.exponent_mean]]), (1, 2))
    mu = predicted_power(particles, beta, MODEL, places, UP_M)
    frac = np.full(places.shape[:2], 0.5)
    q = heard_fraction(mu, MODEL, frac)
    assert q.shape == (2, 2)
    sd = math.sqrt(MODEL.miss_sd_db**2 + 0.5 * MODEL.shadowing_sigma_db**2)
    np.testing.assert_allclose(q[:, 0], ndtr((mu[0] - MODEL.detect_centre_dbm) / sd).mean(axis=1), rtol=1e-12)
    assert q[0, 0] > 0.99 and q[0, 1] < 1e-6  # over the phone / 12 km away
    assert q[1, 0] < q[0, 0]  # the wider circle is farther from it


def test_expected_wait_is_the_whole_timeout_in_silence_and_one_interval_when_loud():
    timeout = 90.0
    silent = np.zeros((1, 3))
    loud = np.full((1, 3), 1.0 / 6.0)  # a frame every 6 s
    assert expected_wait([silent], [np.full(3, 1 / 3)], timeout)[0] == pytest.approx(timeout)
    exact = (1.0 - math.exp(-timeout / 6.0)) * 6.0
    assert expected_wait([loud], [np.full(3, 1 / 3)], timeout, steps=400)[0] == pytest.approx(exact, rel=1e-3)
    # half the posterior where it would be heard, half where not: the average of the two waits
    half = np.array([[1.0 / 6.0, 0.0]])
    assert expected_wait([half], [np.array([0.5, 0.5])], timeout, steps=400)[0] == pytest.approx(
        0.5 * exact + 0.5 * timeout, rel=1e-3)
    # two devices: the first frame of either ends the wait
    both = expected_wait([silent, loud], [np.full(3, 1 / 3), np.full(3, 1 / 3)], timeout, steps=400)[0]
    assert both == pytest.approx(exact, rel=1e-3)
