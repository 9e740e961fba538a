"""The site frame: plan coordinates (x, y, z, m) to setting-out coordinates
(easting E, northing N, level H, m).

North points ``north_deg`` counterclockwise from the plan's +y axis; the plan's
origin is the site point ``(E0, N0, H0)``.  With ``t = north_deg`` in radians,
east ``e = (cos t, sin t)`` and north ``n = (-sin t, cos t)`` in the plan, and

    E = E0 + (x, y) . e,   N = N0 + (x, y) . n,   H = H0 + z.

A rotation and a translation: lengths and angles are those of the plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SiteFrame:
    """Where the plan sits on site: ``north_deg`` (degrees counterclockwise from the
    plan's +y axis) and the site coordinates ``origin_e_m``, ``origin_n_m``,
    ``origin_h_m`` of the plan's origin."""

    north_deg: float = 0.0
    origin_e_m: float = 0.0
    origin_n_m: float = 0.0
    origin_h_m: float = 0.0

    @classmethod
    def of_parameters(cls, parameters: dict) -> SiteFrame:
        """The frame of a package's ``parameters`` (its manifest's; keys
        ``site_north_deg``, ``site_origin_e_m``, ...; a missing key is its default)."""
        from ..params import PARAMETERS

        def get(key: str) -> float:
            return float(parameters.get(key, PARAMETERS[key].default))

        return cls(
            get("site_north_deg"),
            get("site_origin_e_m"),
            get("site_origin_n_m"),
            get("site_origin_h_m"),
        )

    @property
    def east_north_in_plan(self) -> np.ndarray:
        """``(2, 2)``: the unit vectors east and north in plan coordinates (rows)."""
        t = np.radians(self.north_deg)
        return np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]])

    def to_site(self, points_m: np.ndarray) -> np.ndarray:
        """``(..., 3)`` plan points, m -> ``(..., 3)`` site ``(E, N, H)``, m."""
        P = np.asarray(points_m, float)
        en = P[..., :2] @ self.east_north_in_plan.T
        return np.concatenate(
            [
                en + np.array([self.origin_e_m, self.origin_n_m]),
                P[..., 2:3] + self.origin_h_m,
            ],
            axis=-1,
        )

    def to_plan(self, site_m: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_site`: ``(..., 3)`` site ``(E, N, H)`` -> plan, m."""
        S = np.asarray(site_m, float)
        d = S[..., :2] - np.array([self.origin_e_m, self.origin_n_m])
        return np.concatenate([d @ self.east_north_in_plan, S[..., 2:3] - self.origin_h_m], axis=-1)

    def describe(self) -> str:
        """The frame in words, for the reports."""
        return (
            f"site coordinates E, N, H in metres: the plan's origin is E = {self.origin_e_m:g}, "
            f"N = {self.origin_n_m:g}, H = {self.origin_h_m:g}; north points "
            f"{self.north_deg:g} deg counterclockwise from the plan's +y axis"
        )
