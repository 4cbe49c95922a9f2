"""Pachymetry: the corneal thickness map of the structured grid, reference or deformed.

Thickness at a grid column (i, j) is the distance between its anterior node (s = N_L) and its
posterior node (s = 0). Columns are built along the inward reference anterior normal to the
posterior surface (grid.py), so on the reference grid this is exactly the normal thickness
(`CorneaGeometry.thickness_along_normal`). Deformed, a column tilts from the new normal only by
the transverse shear γ, and the column length overestimates the normal thickness by about
t γ²/2 — 0.03 µm for γ = 1 % — so no surface re-intersection is worth its cost and fragility.

The map is located at the anterior nodes' (x, y), as topographers plot pachymetry over the
anterior surface; the thinnest point is the thinnest column (resolution: the grid spacing) of
the whole map or of a central zone. Table 1's cornea thickens from 0.570 mm at the centre to
0.608 mm at r ≈ 4 mm along NT and then thins to 0.539 mm at the NT limbus (its p = 1.5
anterior steepens peripherally faster than the posterior), so its whole-map thinnest point is
on the limbus and the central 9 mm zone's is the centre.
Half and quarter grids give the map of their part (the thinnest point of a symmetric cornea is
on it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class ThinnestPoint:
    thickness_mm: float
    x_mm: float
    y_mm: float


@dataclass(frozen=True, eq=False)
class PachymetryMap:
    """Thickness per grid column, arrays (n_j, n_i) in grid (j, i) order; mm."""

    x_mm: np.ndarray            # anterior node positions of the columns
    y_mm: np.ndarray
    thickness_mm: np.ndarray
    i: np.ndarray               # grid indices of the columns
    j: np.ndarray

    def thinnest(self, zone_diameter_mm: float | None = None) -> ThinnestPoint:
        """The thinnest column of the map, or of the central zone (around the optic axis) —
        the clinical search is central; Table 1's cornea is thinnest at the NT limbus."""
        t = self.thickness_mm
        if zone_diameter_mm is not None:
            if isinstance(zone_diameter_mm, bool) or not isinstance(zone_diameter_mm, (int, float)) \
                    or not zone_diameter_mm > 0:
                raise InputError("zone_diameter_mm", f"must be a number > 0 mm (got {zone_diameter_mm!r})")
            inside = np.hypot(self.x_mm, self.y_mm) <= 0.5 * zone_diameter_mm
            if not inside.any():
                raise InputError("zone_diameter_mm", "the zone holds no grid column: enlarge it")
            t = np.where(inside, t, np.inf)
        k = np.unravel_index(np.argmin(t), t.shape)
        return ThinnestPoint(float(t[k]), float(self.x_mm[k]), float(self.y_mm[k]))

    def central_thickness_mm(self, n_meridian: int) -> float | None:
        """Thickness of the apex column (i = j = N_M/2), None if the grid has none."""
        k = (self.i * 2 == n_meridian) & (self.j * 2 == n_meridian)
        return float(self.thickness_mm[k][0]) if k.any() else None


def thickness_map(grid, positions_mm=None) -> PachymetryMap:
    """Column thickness of the grid at its reference nodes or at `positions_mm` (grid order,
    e.g. grid.nodes + displacement)."""
    pts = grid.nodes if positions_mm is None else np.asarray(positions_mm, dtype=float)
    if pts.shape != grid.nodes.shape:
        raise InputError("positions_mm", f"shape {grid.nodes.shape} (grid order) is required (got {pts.shape})")
    if not np.all(np.isfinite(pts)):
        raise InputError("positions_mm", "every coordinate must be a finite number")
    i, j, s = grid.node_ijs.T
    top, bottom = s == grid.params.n_layers, s == 0
    # both surfaces sorted by (j, i), so their columns pair up and reshape to (n_j, n_i)
    ot, ob = np.lexsort((i[top], j[top])), np.lexsort((i[bottom], j[bottom]))
    ant, post = pts[top][ot], pts[bottom][ob]
    ci, cj = i[top][ot], j[top][ot]
    shape = (len(np.unique(cj)), len(np.unique(ci)))
    thickness = np.linalg.norm(ant - post, axis=1)
    return PachymetryMap(ant[:, 0].reshape(shape), ant[:, 1].reshape(shape), thickness.reshape(shape),
                         ci.reshape(shape), cj.reshape(shape))
