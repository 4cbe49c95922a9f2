"""A patient's elevation map as the reference surfaces (scene section `[topography]`): the fit
of `topography.py`, cached by the file's path, modification time and size, and how far it is
from mirror-symmetric (which decides the symmetric part a scene may solve)."""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import require, require_integer, require_number
from ..inputs import file_sha256_of_key, stat_key
from .topography import MAX_ZERNIKE_ORDER, fit_elevation_csv

MIRROR_TOLERANCE_MM = 1e-5   # a map this close to its mirror image counts as symmetric (10 nm)


@dataclass(frozen=True)
class TopographyParameters:
    """A patient's elevation map instead of the biconic (scene section `[topography]`).

    elevation_csv: the CSV ('' = none: Table 1's biconic of `[geometry]`); zernike_order: the
    highest Zernike order n fitted on top of each surface's best-fit biconic (0..20);
    diameter_mm: the limbus diameter, 0 = the anterior data's diameter (the mesh must not
    extrapolate the surface it is loaded on)."""

    elevation_csv: str = ""
    zernike_order: int = 8
    diameter_mm: float = 0.0

    def __post_init__(self):
        require(isinstance(self.elevation_csv, str), "elevation_csv",
                f"must be a string (got {self.elevation_csv!r})")
        order = self.zernike_order
        require_integer(order, "zernike_order", f"must be an integer 0..{MAX_ZERNIKE_ORDER} (got {order!r})",
                        0, MAX_ZERNIKE_ORDER)
        d = self.diameter_mm
        require_number(d, "diameter_mm", f"must be a number >= 0 mm, 0 = the data's diameter (got {d!r})", 0)
        if self.active:
            self.fit()  # a bad file fails validation, not the run

    @property
    def active(self) -> bool:
        return bool(self.elevation_csv)

    def fit(self):
        """The fitted geometry (`topography.ElevationFit`, CorneaGeometry's surface interface),
        cached by file path, modification time, size and fit arguments. Its `source` is the
        CSV's sha256, so the mesh cache key (a hash of the geometry) follows the content."""
        path = self.elevation_csv
        try:
            key = stat_key(path)
        except OSError as err:
            raise InputError("elevation_csv", f"cannot read {path} ({err.strerror})") from None
        if not os.path.isfile(path):
            raise InputError("elevation_csv", f"{path} is not a file")
        return _fit_cached(*key, self.zernike_order, float(self.diameter_mm))

    def report(self) -> dict:
        """What summary.json's `geometry_fit` holds."""
        fit = self.fit()

        def surface(s):
            return {"radius_x_mm": s.radius_x_mm, "radius_y_mm": s.radius_y_mm,
                    "asphericity": s.asphericity, "apex_z_mm": s.apex_z_mm,
                    "rms_mm": s.rms_mm, "n_points": s.n_points,
                    "data_radius_mm": s.normalisation_radius_mm}

        return {"elevation_csv": self.elevation_csv, "sha256": fit.source.removeprefix("sha256:"),
                "zernike_order": self.zernike_order,
                "anterior_rms_mm": fit.anterior.rms_mm, "posterior_rms_mm": fit.posterior.rms_mm,
                "diameter_mm": fit.diameter_mm, "central_thickness_mm": fit.central_thickness_mm,
                "anterior": surface(fit.anterior), "posterior": surface(fit.posterior)}


@functools.lru_cache(maxsize=16)
def _fit_cached(path: str, mtime_ns: int, size: int, order: int, diameter_mm: float):
    try:
        fit = fit_elevation_csv(path, order, diameter_mm if diameter_mm > 0 else None)
    except InputError as err:
        if err.field == "diameter_mm" and diameter_mm > 0:
            raise InputError("diameter_mm", err.allowed) from None
        if err.field == "zernike_order":
            raise
        if err.field == "elevation_csv":  # the message names the file already
            raise
        raise InputError("elevation_csv", f"{path}: {err.field}: {err.allowed}") from None
    return dataclasses.replace(fit, source="sha256:" + file_sha256_of_key(path, mtime_ns, size))


def mirror_asymmetry_mm(fit, n: int = 41) -> tuple[float, float]:
    """Largest height difference of either fitted surface from its mirror image about x = 0
    and about y = 0 (mm), over the limbus disk."""
    r = fit.limbus_radius_mm
    t = np.linspace(-r, r, n)
    x, y = (a.ravel() for a in np.meshgrid(t, t))
    keep = np.hypot(x, y) <= r
    x, y = x[keep], y[keep]
    dx = max(float(np.max(np.abs(f(x, y) - f(-x, y)))) for f in (fit.anterior_z, fit.posterior_z))
    dy = max(float(np.max(np.abs(f(x, y) - f(x, -y)))) for f in (fit.anterior_z, fit.posterior_z))
    return dx, dy
