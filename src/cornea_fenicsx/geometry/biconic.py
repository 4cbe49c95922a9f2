"""Corneal geometry: anterior and posterior biconic surfaces of clinical parameters (paper Table 1).

Axes: x nasal-temporal (NT), y superior-inferior (SI, +y superior), z the optic axis pointing
anteriorly; the anterior apex is at the origin and the posterior apex at z = -thickness.

Each surface is a biconic with sag (depth below its apex, mm)

    s(x, y) = (c_x x² + c_y y²) / (1 + sqrt(1 - p c_x² x² - p c_y² y²)),   c = 1/R,

where p = 1 + Q is the asphericity in the conic form r² = 2Rz - p z² (MODEL.md §1: only this
reading reproduces Table 1's 2.48 mm apex elevation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import is_finite, require, require_number


@dataclass(frozen=True)
class Biconic:
    """One biconic surface: radii along x and y (mm) and asphericity p = 1 + Q (dimensionless)."""

    radius_x_mm: float
    radius_y_mm: float
    asphericity: float

    def _terms(self, x, y):
        cx, cy, p = 1.0 / self.radius_x_mm, 1.0 / self.radius_y_mm, self.asphericity
        root = np.sqrt(1.0 - p * (cx * x) ** 2 - p * (cy * y) ** 2)
        return cx, cy, p, root

    def sag(self, x, y):
        """Depth of the surface below its apex at (x, y), mm (positive away from the apex)."""
        cx, cy, _, root = self._terms(x, y)
        return (cx * x**2 + cy * y**2) / (1.0 + root)

    def sag_gradient(self, x, y):
        """(ds/dx, ds/dy) of the sag."""
        cx, cy, p, root = self._terms(x, y)
        num = cx * x**2 + cy * y**2
        den = 1.0 + root
        dden_dx = -p * cx**2 * x / root
        dden_dy = -p * cy**2 * y / root
        return ((2 * cx * x * den - num * dden_dx) / den**2,
                (2 * cy * y * den - num * dden_dy) / den**2)

    def max_radius_mm(self) -> float:
        """Largest in-plane radius at which the sag is real along every meridian."""
        c = 1.0 / min(self.radius_x_mm, self.radius_y_mm)
        return math.inf if self.asphericity <= 0 else 1.0 / (c * math.sqrt(self.asphericity))


@dataclass(frozen=True)
class CorneaGeometry:
    """Clinical description of the cornea (defaults: paper Table 1). Lengths in mm.

    The steepest meridian is NT (x) and the flattest SI (y), as in Table 1; the apex elevation
    (anterior sag at the limbus) is a consequence of these numbers, reported, not prescribed.
    """

    central_thickness_mm: float = 0.57
    diameter_mm: float = 10.60
    anterior_radius_steep_mm: float = 7.56
    anterior_radius_flat_mm: float = 7.41
    anterior_asphericity: float = 1.50
    posterior_radius_steep_mm: float = 6.47
    posterior_radius_flat_mm: float = 6.07
    posterior_asphericity: float = 1.00

    def __post_init__(self):
        for name, value in self.__dict__.items():
            require(is_finite(value), name, "a finite number is required")
        for name in ("central_thickness_mm", "diameter_mm", "anterior_radius_steep_mm",
                     "anterior_radius_flat_mm", "posterior_radius_steep_mm",
                     "posterior_radius_flat_mm"):
            value = getattr(self, name)
            require_number(value, name, f"must be > 0 mm (got {value})", 0, lo_open=True)
        if self.central_thickness_mm >= 0.5 * self.diameter_mm:
            raise InputError("central_thickness_mm", "must be less than half the diameter")
        r = 0.5 * self.diameter_mm
        for side, surface in (("anterior", self.anterior), ("posterior", self.posterior)):
            # the posterior limbus ring lies inside the anterior one, so r bounds both surfaces
            if r >= surface.max_radius_mm():
                raise InputError("diameter_mm", f"must be < {2 * surface.max_radius_mm():.3f} mm, "
                                 f"where the {side} biconic stops being real")

    @property
    def anterior(self) -> Biconic:
        return Biconic(self.anterior_radius_steep_mm, self.anterior_radius_flat_mm,
                       self.anterior_asphericity)

    @property
    def posterior(self) -> Biconic:
        return Biconic(self.posterior_radius_steep_mm, self.posterior_radius_flat_mm,
                       self.posterior_asphericity)

    @property
    def limbus_radius_mm(self) -> float:
        return 0.5 * self.diameter_mm

    def anterior_z(self, x, y):
        return -self.anterior.sag(x, y)

    def posterior_z(self, x, y):
        return -self.central_thickness_mm - self.posterior.sag(x, y)

    def anterior_normal(self, x, y):
        """Outward (anterior-pointing) unit normal of the anterior surface, shape (..., 3)."""
        gx, gy = self.anterior.sag_gradient(x, y)
        n = np.stack([gx, gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def apex_elevation_mm(self, n_angles: int = 360) -> float:
        """Mean anterior sag on the limbus ring (Table 1's 'apex elevation')."""
        t = np.linspace(0, 2 * np.pi, n_angles, endpoint=False)
        r = self.limbus_radius_mm
        return float(np.mean(self.anterior.sag(r * np.cos(t), r * np.sin(t))))

    def thickness_along_normal(self, x, y, iterations: int = 30):
        """Distance from the anterior point above (x, y) to the posterior surface along the
        inward anterior normal (mm), by a vectorised secant/Newton iteration."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        p0 = np.stack([x, y, self.anterior_z(x, y)], axis=-1)
        inward = -self.anterior_normal(x, y)

        def gap(t):
            q = p0 + t[..., None] * inward
            return q[..., 2] - self.posterior_z(q[..., 0], q[..., 1])

        t = np.full(x.shape, self.central_thickness_mm)
        h = 1e-7
        for _ in range(iterations):
            g = gap(t)
            dg = (gap(t + h) - gap(t - h)) / (2 * h)
            step = g / dg
            t = t - step
            if np.all(np.abs(step) < 1e-14):
                break
        if not np.all(np.isfinite(t)) or np.any(t <= 0):
            raise InputError("geometry", "the anterior normals do not meet the posterior surface "
                             "inside the limbus: check radii, asphericities and thickness")
        return t
