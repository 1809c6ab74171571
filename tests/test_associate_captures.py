"""Association on public captures of single known phones (Baccichet et al., GPL-3: fetched by
tools/fetch_probe_captures.py, never committed). Skipped when the captures are absent."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tools.associate_captures import MERGES, evaluate  # noqa: E402
from tools.fetch_probe_captures import CAPTURES, DEFAULT_DIR  # noqa: E402

FOLDER = Path(os.environ.get("COSIM_PROBE_CAPTURES", DEFAULT_DIR))
pytestmark = pytest.mark.skipif(not all((FOLDER / n).is_file() for n in CAPTURES),
                                reason=f"public captures absent from {FOLDER} (python tools/fetch_probe_captures.py)")


@pytest.fixture(scope="module")
def result():
    return evaluate(FOLDER)


def test_each_phone_is_found_with_95_percent_of_its_frames_in_one_device(result):
    for label, r in result["single"].items():
        assert r["largest_share"] >= 0.95, label
        assert r["devices"] <= 2 or r["largest_share"] >= 0.98, label
    assert result["single"]["iPhone11-B"]["addresses"] == 465  # the capture: 782 frames, 465 addresses
    assert result["single"]["iPhone11-B"]["probe_requests"] == 782


def test_merged_phones_of_different_models_are_never_mixed(result):
    for name in ("five models", "three models"):
        r = result["merged"][name]
        assert r["precision"] == 1.0 and r["mixed_groups"] == 0, name
        assert r["min_largest_share"] >= 0.95 and r["recall"] >= 0.95, name


def test_two_phones_of_one_model_and_os_are_the_stated_limit(result):
    r = result["merged"]["two iPhone 11 (same model)"]
    assert r["mixed_groups"] == 1 and set(MERGES["two iPhone 11 (same model)"]) <= set(result["single"])
