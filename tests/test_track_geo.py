"""Geo-transform (metres <-> pixels) and lon/lat through the net's projection."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from memphis_sumo import paths
from memphis_sumo.errors import UserError
from memphis_sumo.track.geo import GeoReference, GeoTransform, from_lonlat, to_lonlat
from memphis_sumo.track.netdata import read_net

finite = st.floats(-1e5, 1e5, allow_nan=False)


@given(
    x_min=finite,
    y_max=finite,
    res=st.floats(0.01, 10.0),
    x=finite,
    y=finite,
)
def test_transform_round_trip(x_min, y_max, res, x, y):
    t = GeoTransform(x_min, y_max, res, 100, 100)
    col, row = t.xy_to_px(x, y)
    x2, y2 = t.px_to_xy(col, row)
    assert math.isclose(x2, x, abs_tol=1e-6 * max(1.0, abs(x), abs(x_min)))
    assert math.isclose(y2, y, abs_tol=1e-6 * max(1.0, abs(y), abs(y_max)))


def test_transform_orientation_and_pixel_centres():
    t = GeoTransform(x_min_m=100.0, y_max_m=50.0, m_per_px=0.5, width_px=40, height_px=20)
    # the north-west corner is (col 0, row 0); going east increases col, going north
    # decreases row
    assert t.xy_to_px(100.0, 50.0) == (0.0, 0.0)
    col, row = t.xy_to_px(np.array([101.0, 100.0]), np.array([50.0, 51.0]))
    assert col.tolist() == [2.0, 0.0] and row.tolist() == [0.0, -2.0]
    # the centre of pixel (row 3, col 7) floors back to it
    x, y = t.px_to_xy(7.5, 3.5)
    c, r = t.xy_to_px(x, y)
    assert (int(c), int(r)) == (7, 3)
    assert t.x_max_m == 120.0 and t.y_min_m == 40.0
    assert GeoTransform.from_dict(t.to_dict()) == t


UTM16 = GeoReference(
    (-230842.80, -3888757.23), "+proj=utm +zone=16 +ellps=WGS84 +datum=WGS84 +units=m +no_defs"
)


@settings(max_examples=200)
@given(lon=st.floats(-92.9, -87.1), lat=st.floats(-60.0, 70.0))
def test_lonlat_round_trip(lon, lat):
    x, y = UTM16.from_lonlat(lon, lat)
    lon2, lat2 = UTM16.to_lonlat(x, y)
    assert abs(lon2 - lon) < 1e-9 and abs(lat2 - lat) < 1e-9


def test_utm_known_values():
    # The zone's central meridian on the equator is (500000 E, 0 N); a degree of latitude
    # there is 110574 m (WGS84) times the 0.9996 scale factor.
    ref = GeoReference((0.0, 0.0), "+proj=utm +zone=16 +datum=WGS84")
    x, y = ref.from_lonlat(-87.0, 0.0)
    assert abs(x - 500000.0) < 1e-6 and abs(y) < 1e-6
    _, y1 = ref.from_lonlat(-87.0, 1.0)
    assert abs(y1 - 0.9996 * 110574.4) < 1.0


def test_no_projection_is_a_user_error():
    with pytest.raises(UserError, match="no geo-projection"):
        GeoReference((0.0, 0.0), "!").to_lonlat(0.0, 0.0)


def test_lonlat_matches_netconvert_projection(uofm_network):
    """Our projection puts every OSM node where netconvert (PROJ) put its junction."""
    net = read_net(uofm_network.net_file)
    nodes = {
        n.get("id"): (float(n.get("lon")), float(n.get("lat")))
        for n in ET.parse(paths.DEFAULT_OSM).getroot().iter("node")
    }
    pairs = [(nodes[j.id], (j.x_m, j.y_m)) for j in net.junctions.values() if j.id in nodes]
    assert len(pairs) >= 10
    lonlat = np.array([p[0] for p in pairs])
    xy = np.array([p[1] for p in pairs])
    x, y = from_lonlat(net, lonlat[:, 0], lonlat[:, 1])
    assert np.abs(x - xy[:, 0]).max() < 0.05 and np.abs(y - xy[:, 1]).max() < 0.05
    lon, lat = to_lonlat(net, xy[:, 0], xy[:, 1])
    assert np.abs(lon - lonlat[:, 0]).max() < 1e-6 and np.abs(lat - lonlat[:, 1]).max() < 1e-6
    # the georef in track.json works without the net
    ref = GeoReference.from_dict(net.georef.to_dict())
    assert np.allclose(ref.from_lonlat(lonlat[:, 0], lonlat[:, 1]), (x, y))
