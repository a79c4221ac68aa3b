"""Geo-transform between SUMO x/y metres and raster pixels, and the net's lon/lat projection.

Pixel convention (docs/architecture.md): `mask[row, col]`, row 0 is the north edge,
`col = (x - x_min) / m_per_px`, `row = (y_max - y) / m_per_px`. Pixel `(row, col)` covers the
continuous square `[col, col + 1) x [row, row + 1)`, so its centre is at `(col + 0.5, row + 0.5)`
and `int(col), int(row)` (floor) indexes the pixel a point falls in.

Lon/lat goes through the net's own geo-reference (`<location netOffset=... projParameter=...>`),
kept in track.json so it works without the net file and without pyproj: UTM projections (what
netconvert writes for OSM input) are computed here with the Krueger series (sub-millimetre
within a zone); other proj strings fall back to pyproj when it is installed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from memphis_sumo.errors import UserError


@dataclass(frozen=True)
class GeoTransform:
    """Affine map SUMO metres <-> pixels of a north-up raster of `height_px` x `width_px`."""

    x_min_m: float
    y_max_m: float
    m_per_px: float
    width_px: int
    height_px: int

    def xy_to_px(self, x_m: Any, y_m: Any) -> tuple[Any, Any]:
        """SUMO metres -> continuous pixel coordinates `(col, row)` (floats, vectorised)."""
        col = (np.asarray(x_m, dtype=np.float64) - self.x_min_m) / self.m_per_px
        row = (self.y_max_m - np.asarray(y_m, dtype=np.float64)) / self.m_per_px
        return col, row

    def px_to_xy(self, col: Any, row: Any) -> tuple[Any, Any]:
        """Continuous pixel coordinates `(col, row)` -> SUMO metres `(x, y)` (vectorised)."""
        x = self.x_min_m + np.asarray(col, dtype=np.float64) * self.m_per_px
        y = self.y_max_m - np.asarray(row, dtype=np.float64) * self.m_per_px
        return x, y

    @property
    def x_max_m(self) -> float:
        return self.x_min_m + self.width_px * self.m_per_px

    @property
    def y_min_m(self) -> float:
        return self.y_max_m - self.height_px * self.m_per_px

    def to_dict(self) -> dict[str, float | int]:
        return {
            "x_min_m": self.x_min_m,
            "y_max_m": self.y_max_m,
            "m_per_px": self.m_per_px,
            "width_px": self.width_px,
            "height_px": self.height_px,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GeoTransform:
        return cls(
            x_min_m=float(data["x_min_m"]),
            y_max_m=float(data["y_max_m"]),
            m_per_px=float(data["m_per_px"]),
            width_px=int(data["width_px"]),
            height_px=int(data["height_px"]),
        )


# --- lon/lat ------------------------------------------------------------------------------

_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_UTM_K0 = 0.9996
_N = _WGS84_F / (2.0 - _WGS84_F)
_A_RECT = _WGS84_A / (1.0 + _N) * (1.0 + _N**2 / 4.0 + _N**4 / 64.0 + _N**6 / 256.0)
_ALPHA = (
    _N / 2 - 2 * _N**2 / 3 + 5 * _N**3 / 16 + 41 * _N**4 / 180,
    13 * _N**2 / 48 - 3 * _N**3 / 5 + 557 * _N**4 / 1440,
    61 * _N**3 / 240 - 103 * _N**4 / 140,
    49561 * _N**4 / 161280,
)
_BETA = (
    _N / 2 - 2 * _N**2 / 3 + 37 * _N**3 / 96 - _N**4 / 360,
    _N**2 / 48 + _N**3 / 15 - 437 * _N**4 / 1440,
    17 * _N**3 / 480 - 37 * _N**4 / 840,
    4397 * _N**4 / 161280,
)
_DELTA = (
    2 * _N - 2 * _N**2 / 3 - 2 * _N**3 + 116 * _N**4 / 45,
    7 * _N**2 / 3 - 8 * _N**3 / 5 - 227 * _N**4 / 45,
    56 * _N**3 / 15 - 136 * _N**4 / 35,
    4279 * _N**4 / 630,
)
_SQRT_N_FACTOR = 2.0 * math.sqrt(_N) / (1.0 + _N)


def _utm_forward(lon: np.ndarray, lat: np.ndarray, zone: int, south: bool):
    lam = np.radians(lon - (zone * 6 - 183))
    phi = np.radians(lat)
    sin_phi = np.sin(phi)
    t = np.sinh(np.arctanh(sin_phi) - _SQRT_N_FACTOR * np.arctanh(_SQRT_N_FACTOR * sin_phi))
    xi_p = np.arctan2(t, np.cos(lam))
    eta_p = np.arctanh(np.sin(lam) / np.sqrt(1.0 + t * t))
    xi, eta = xi_p.copy(), eta_p.copy()
    for j, a in enumerate(_ALPHA, start=1):
        xi += a * np.sin(2 * j * xi_p) * np.cosh(2 * j * eta_p)
        eta += a * np.cos(2 * j * xi_p) * np.sinh(2 * j * eta_p)
    easting = 500000.0 + _UTM_K0 * _A_RECT * eta
    northing = (10000000.0 if south else 0.0) + _UTM_K0 * _A_RECT * xi
    return easting, northing


def _utm_inverse(easting: np.ndarray, northing: np.ndarray, zone: int, south: bool):
    xi = (northing - (10000000.0 if south else 0.0)) / (_UTM_K0 * _A_RECT)
    eta = (easting - 500000.0) / (_UTM_K0 * _A_RECT)
    xi_p, eta_p = xi.copy(), eta.copy()
    for j, b in enumerate(_BETA, start=1):
        xi_p -= b * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
        eta_p -= b * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
    chi = np.arcsin(np.sin(xi_p) / np.cosh(eta_p))
    phi = chi.copy()
    for j, d in enumerate(_DELTA, start=1):
        phi += d * np.sin(2 * j * chi)
    lam = np.arctan2(np.sinh(eta_p), np.cos(xi_p))
    return np.degrees(lam) + (zone * 6 - 183), np.degrees(phi)


@dataclass(frozen=True)
class GeoReference:
    """A SUMO net's `<location>`: `x = projected_x + net_offset_x`, projection as a proj string."""

    net_offset_m: tuple[float, float]
    proj_parameter: str
    conv_boundary_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    orig_boundary: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def has_projection(self) -> bool:
        return self.proj_parameter.strip() not in ("", "!")

    def _utm_zone(self) -> tuple[int, bool] | None:
        p = self.proj_parameter
        if not re.search(r"\+proj=utm\b", p):
            return None
        if re.search(r"\+(ellps|datum)=(?!WGS84)", p):
            return None
        zone = re.search(r"\+zone=(\d+)", p)
        if zone is None:
            return None
        return int(zone.group(1)), bool(re.search(r"\+south\b", p))

    def _require(self) -> None:
        if not self.has_projection:
            raise UserError(
                "net has no geo-projection (projParameter '!'): give SUMO x/y instead of lat/lon"
            )

    def to_lonlat(self, x_m: Any, y_m: Any) -> tuple[np.ndarray, np.ndarray]:
        """SUMO x/y metres -> (lon, lat) degrees WGS84 (vectorised)."""
        self._require()
        px = np.asarray(x_m, dtype=np.float64) - self.net_offset_m[0]
        py = np.asarray(y_m, dtype=np.float64) - self.net_offset_m[1]
        utm = self._utm_zone()
        if utm is not None:
            return _utm_inverse(px, py, *utm)
        proj = self._pyproj()
        lon, lat = proj(px, py, inverse=True)
        return np.asarray(lon), np.asarray(lat)

    def from_lonlat(self, lon: Any, lat: Any) -> tuple[np.ndarray, np.ndarray]:
        """(lon, lat) degrees WGS84 -> SUMO x/y metres (vectorised)."""
        self._require()
        lon = np.asarray(lon, dtype=np.float64)
        lat = np.asarray(lat, dtype=np.float64)
        utm = self._utm_zone()
        if utm is not None:
            px, py = _utm_forward(lon, lat, *utm)
        else:
            px, py = self._pyproj()(lon, lat)
        return np.asarray(px) + self.net_offset_m[0], np.asarray(py) + self.net_offset_m[1]

    def _pyproj(self):
        try:
            import pyproj
        except ImportError:
            raise UserError(
                f"projection {self.proj_parameter!r}: only UTM/WGS84 is built in; "
                "install pyproj for other projections"
            ) from None
        return pyproj.Proj(self.proj_parameter)

    def to_dict(self) -> dict[str, Any]:
        return {
            "net_offset_m": list(self.net_offset_m),
            "proj_parameter": self.proj_parameter,
            "conv_boundary_m": list(self.conv_boundary_m),
            "orig_boundary": list(self.orig_boundary),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GeoReference:
        return cls(
            net_offset_m=tuple(float(v) for v in data["net_offset_m"]),  # type: ignore[arg-type]
            proj_parameter=str(data["proj_parameter"]),
            conv_boundary_m=tuple(float(v) for v in data["conv_boundary_m"]),  # type: ignore[arg-type]
            orig_boundary=tuple(float(v) for v in data["orig_boundary"]),  # type: ignore[arg-type]
        )


def _georef_of(net: Any) -> GeoReference:
    """A GeoReference from a GeoReference, our NetData, or a sumolib Net."""
    if isinstance(net, GeoReference):
        return net
    georef = getattr(net, "georef", None)
    if isinstance(georef, GeoReference):
        return georef
    location = getattr(net, "_location", None)  # sumolib.net.Net
    if isinstance(location, dict):
        return GeoReference(
            net_offset_m=tuple(float(v) for v in location["netOffset"].split(",")),  # type: ignore[arg-type]
            proj_parameter=location["projParameter"],
        )
    raise TypeError(f"no geo-reference in {type(net).__name__}")


def to_lonlat(net: Any, x_m: Any, y_m: Any) -> tuple[np.ndarray, np.ndarray]:
    """SUMO x/y -> (lon, lat) through `net`'s projection (GeoReference, NetData or sumolib Net)."""
    return _georef_of(net).to_lonlat(x_m, y_m)


def from_lonlat(net: Any, lon: Any, lat: Any) -> tuple[np.ndarray, np.ndarray]:
    """(lon, lat) -> SUMO x/y through `net`'s projection (GeoReference, NetData or sumolib Net)."""
    return _georef_of(net).from_lonlat(lon, lat)
