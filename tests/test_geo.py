import numpy as np
import pytest

from cosim.geo import GeoOrigin


def test_enu_round_trip_is_exact_over_the_area():
    origin = GeoOrigin(46.518, 6.566, 400.0)
    e = np.array([0.0, 1000.0, -250.0, 5000.0])
    n = np.array([0.0, 1000.0, 730.0, -5000.0])
    u = np.array([0.0, 80.0, 100.0, 120.0])
    lat, lon, alt = origin.to_geodetic(e, n, u)
    e2, n2, u2 = origin.to_enu(lat, lon, alt)
    assert np.max(np.abs(np.stack([e2 - e, n2 - n, u2 - u]))) < 1e-6


def test_north_and_east_point_the_right_way():
    origin = GeoOrigin(46.518, 6.566, 400.0)
    lat, lon, _ = origin.to_geodetic(0.0, 1000.0, 0.0)
    assert lat > origin.lat_deg and abs(lon - origin.lon_deg) < 1e-9
    # One km north is about 1/111.2 of a degree at this latitude.
    assert lat - origin.lat_deg == pytest.approx(1000.0 / 111_180.0, rel=2e-3)
    lat, lon, _ = origin.to_geodetic(1000.0, 0.0, 0.0)
    assert lon > origin.lon_deg
    assert (lon - origin.lon_deg) * 111_320.0 * np.cos(np.radians(46.518)) == pytest.approx(1000.0, rel=3e-3)


def test_invalid_origin_is_refused():
    with pytest.raises(ValueError, match="latitude"):
        GeoOrigin(95.0, 0.0)
