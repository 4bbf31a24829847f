"""Latitude/longitude <-> local NED around a home position (local tangent plane).

Mission items arrive as WGS-84 latitude/longitude (degE7 in the *_INT frames); the plant and the
guidance work in a local NED frame whose origin is the home position. Over the few hundred metres
an AUV mission spans, the tangent-plane approximation with the WGS-84 meridian and prime-vertical
radii of curvature at home is exact to well under a millimetre per 100 m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

_A = 6378137.0  # WGS-84 semi-major axis, m
_E2 = 6.69437999014e-3  # WGS-84 first eccentricity squared


@dataclass(frozen=True)
class Home:
    """Origin of the local NED frame: latitude/longitude in degrees, altitude (AMSL) in metres."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 < self.lat_deg < 90.0):
            raise ValueError(f"home latitude {self.lat_deg!r} deg is not in (-90, 90)")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"home longitude {self.lon_deg!r} deg is not in [-180, 180]")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"home altitude {self.alt_m!r} m is not a finite number")

    @cached_property
    def radii(self) -> tuple[float, float]:
        """(meridian radius, parallel radius) at home, m (computed once per home: every uploaded
        item is converted, see mission.sanity)."""
        s = math.sin(math.radians(self.lat_deg))
        w = math.sqrt(1.0 - _E2 * s * s)
        r_meridian = _A * (1.0 - _E2) / w**3
        r_normal = _A / w
        return r_meridian, r_normal * math.cos(math.radians(self.lat_deg))

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(north, east, down) in metres of a point given in degrees and metres AMSL."""
        r_n, r_e = self.radii
        dlon = (lon_deg - self.lon_deg + 180.0) % 360.0 - 180.0
        return (
            math.radians(lat_deg - self.lat_deg) * r_n,
            math.radians(dlon) * r_e,
            self.alt_m - alt_m,
        )

    def to_geodetic(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """Inverse of :meth:`to_ned`: (lat_deg, lon_deg, alt_m AMSL)."""
        r_n, r_e = self.radii
        lon = self.lon_deg + math.degrees(east_m / r_e)
        lon = (lon + 180.0) % 360.0 - 180.0
        return self.lat_deg + math.degrees(north_m / r_n), lon, self.alt_m - down_m


#: Default home: the MDM Lab test basin is not public; Florence (Arno at Ponte Vecchio) stands in.
DEFAULT_HOME = Home(43.7680, 11.2531, 0.0)
