"""Limits that agree with each other: the raster cap with PIL's decompression-bomb limit (a track
that is written must load again), the traffic amount with memory, and the projection recorded."""

from __future__ import annotations

import pytest
from PIL import Image

from memphis_sumo.cli import main
from memphis_sumo.sumo.build import MAX_TRIPS, BuildConfig
from memphis_sumo.track.build import RasteriseConfig, pixel_cap


def test_raster_cap_is_pils_limit() -> None:
    assert pixel_cap(RasteriseConfig().max_pixels) == Image.MAX_IMAGE_PIXELS
    assert pixel_cap(1000) == 1000


def test_a_track_pil_would_refuse_is_never_written(capsys, tmp_path, uofm_network) -> None:
    """At 0.2 m/px the whole embedded network is ~250 M pixels: under the old 400 M cap it was
    written, then every load of it failed (PIL refuses > 179 M)."""
    out = tmp_path / "big"
    argv = ["rasterise", "--mode", "network", "--circuit", "none", "--resolution", "0.2"]
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "over the cap of 89 M" in err[0], err[0]
    assert not out.exists()


def test_trip_count_is_bounded() -> None:
    BuildConfig(vehicles_per_hour=MAX_TRIPS / 4, duration_s=4 * 3600).validate()
    with pytest.raises(ValueError, match="over the limit of 1000000"):
        BuildConfig(vehicles_per_hour=MAX_TRIPS / 4, duration_s=4 * 3600 + 1).validate()
    with pytest.raises(ValueError, match="vehicles_per_hour"):
        BuildConfig(vehicles_per_hour=1e9, duration_s=1).validate()


def test_build_json_records_the_utm_zone(uofm_network) -> None:
    projection = uofm_network.manifest["projection"]
    assert projection["utm_zone"] == 16  # Memphis, TN lies at 90 W: zone 16
    assert "+proj=utm" in projection["proj"]
