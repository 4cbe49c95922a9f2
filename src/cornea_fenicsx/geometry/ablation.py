"""Photorefractive keratectomy (PRK): Munnerlyn's ablation profile and the ablated grid
(docs/treatments.md).

Profile. The optical zone (diameter D = 2h) is given the power of the intended correction S
(diopters, myopic < 0) by replacing the anterior sphere R1 with R2,

    (n − 1)/R2 = (n − 1)/R1 + S,   n = STROMA_INDEX = 1.376 (designing and measuring alike),

i.e. the ablation depth is the difference of the two spheres' sags, a(r) = C + s2(r) − s1(r) for
r <= h, s_R(r) = R − √(R² − r²). Without a transition zone, myopia: C = s1(h) − s2(h) (zero at the
zone's edge, deepest at the centre: Munnerlyn's t0 = s1(h) − s2(h) ≈ |S| D²/(8(n − 1)) ≈ |S| D²/3
µm, D in mm); hyperopia: C = 0 (zero at the centre, deepest at the edge). The transition zone (an
annulus of radial width T) blends a(h), a'(h) to 0, 0 by a cubic; for myopia C is raised by
−T a'(h)/3 so that the blend is (1 − t)³ and never negative (the transition deepens the centre).

Ablated grid. Tissue is removed along the optic axis (z) from the loaded, measured eye, where
the laser works: a column's new anterior point is where it meets the surface z = S(x, y) − a(x, y),
S the loaded anterior surface (a fitted height function). The cut's column parameter is carried
to the stress-free reference (the Q1 displacement is linear along column edges, so the same
parameter is the same material), and the column's nodes are redistributed equally between its
posterior node and the cut: the topology, tags and limbus stay, the grid stays conforming, and the
trusswork and fibre directions built on the new nodes follow the thinner cornea.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import is_finite, require, require_choice, require_number
from .columns import column_nodes, node_depths, point_on_columns, redistribute

SURGERY_KINDS = ("none", "prk")
STROMA_INDEX = 1.376
MIN_RESIDUAL_UM = 250.0


@dataclass(frozen=True)
class SurgeryParameters:
    """kind 'none' | 'prk'; correction_D: intended spherical change of the anterior corneal power
    (stroma index 1.376; myopic < 0, hyperopic > 0); cylinder_D: astigmatic correction (not
    modelled: must be 0); optical_zone_mm: diameter; transition_zone_mm: radial width of the
    blend annulus around it."""

    kind: str = "none"
    correction_D: float = 0.0
    cylinder_D: float = 0.0
    optical_zone_mm: float = 6.5
    transition_zone_mm: float = 0.75

    def __post_init__(self):
        require_choice(self.kind, "kind", SURGERY_KINDS)
        for name in ("correction_D", "cylinder_D", "optical_zone_mm", "transition_zone_mm"):
            require(is_finite(getattr(self, name)), name, "must be a finite number")
        require_number(self.correction_D, "correction_D",
                       f"must be in [-20, 10] D (myopic < 0; got {self.correction_D})", -20.0, 10.0)
        require(self.cylinder_D == 0.0, "cylinder_D", "astigmatic (toric) ablation is not modelled: "
                "must be 0; give the spherical equivalent in correction_D")
        require_number(self.optical_zone_mm, "optical_zone_mm",
                       f"must be in (0, 10] mm (got {self.optical_zone_mm})", 0.0, 10.0, lo_open=True)
        require_number(self.transition_zone_mm, "transition_zone_mm",
                       f"must be in [0, 3] mm (got {self.transition_zone_mm})", 0.0, 3.0)

    @property
    def active(self) -> bool:
        return self.kind != "none"

    @property
    def ablation_zone_mm(self) -> float:
        """Diameter of the whole ablated disk: optical zone plus the transition annulus."""
        return self.optical_zone_mm + 2.0 * self.transition_zone_mm

    def profile(self, radius_mm: float) -> "MunnerlynProfile":
        """The ablation profile on an anterior surface of central radius R1 = radius_mm."""
        return MunnerlynProfile(radius_mm, self.correction_D, self.optical_zone_mm, self.transition_zone_mm)


def _sag(R, r):
    return R - np.sqrt(R * R - r * r)


def _slope(R, r):
    return r / np.sqrt(R * R - r * r)


@dataclass(frozen=True)
class MunnerlynProfile:
    """Ablation depth a(r) in mm (`depth`), centred on the optic axis."""

    radius_mm: float
    correction_D: float
    optical_zone_mm: float
    transition_zone_mm: float
    index: float = STROMA_INDEX

    @property
    def post_radius_mm(self) -> float:
        power = (self.index - 1.0) * 1000.0 / self.radius_mm + self.correction_D
        return (self.index - 1.0) * 1000.0 / power

    def _edge(self):
        """(C, a(h), a'(h)) of the optical-zone part a(r) = C + s2(r) − s1(r)."""
        h, T = 0.5 * self.optical_zone_mm, self.transition_zone_mm
        R1, R2 = self.radius_mm, self.post_radius_mm
        diff_h, slope_h = _sag(R2, h) - _sag(R1, h), _slope(R2, h) - _slope(R1, h)
        if self.correction_D < 0:
            edge = -T * slope_h / 3.0
            return edge - diff_h, edge, slope_h
        return 0.0, diff_h, slope_h

    def depth(self, x, y):
        """a at in-plane points (mm, >= 0)."""
        if self.correction_D == 0:
            return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)
        r = np.hypot(x, y)
        h, T = 0.5 * self.optical_zone_mm, self.transition_zone_mm
        C, p0, m0 = self._edge()
        R1, R2 = self.radius_mm, self.post_radius_mm
        inner = np.minimum(r, h)
        a = C + _sag(R2, inner) - _sag(R1, inner)
        if T > 0:
            t = np.clip((r - h) / T, 0.0, 1.0)
            blend = p0 * (2 * t**3 - 3 * t**2 + 1) + T * m0 * (t**3 - 2 * t**2 + t)
            a = np.where(r > h, blend, a)
        else:
            a = np.where(r > h, 0.0, a)
        return np.maximum(a, 0.0)

    @property
    def centre_depth_mm(self) -> float:
        return float(self.depth(0.0, 0.0))

    @property
    def max_depth_mm(self) -> float:
        r = np.linspace(0.0, 0.5 * self.optical_zone_mm + self.transition_zone_mm, 2001)
        return float(self.depth(r, 0.0 * r).max())


def munnerlyn_approx_um(correction_D: float, optical_zone_mm: float) -> float:
    """The rule of thumb t0 ≈ |S| D² / 3 µm."""
    return abs(correction_D) * optical_zone_mm**2 / 3.0


def check_bed(surgery: SurgeryParameters, geometry, field: str = "surgery.correction_D") -> None:
    """Refuse an ablation deeper than the cornea or leaving less than MIN_RESIDUAL_UM, from the
    geometry's thickness along the anterior normal (a surgeon's pachymetry)."""
    if not surgery.active or surgery.correction_D == 0:
        return
    a_r = geometry.anterior.radius_x_mm, geometry.anterior.radius_y_mm
    profile = surgery.profile(2.0 / (1.0 / a_r[0] + 1.0 / a_r[1]))
    r = np.linspace(0.0, 0.5 * surgery.ablation_zone_mm, 41)
    t = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    x, y = (r[:, None] * np.cos(t)).ravel(), (r[:, None] * np.sin(t)).ravel()
    residual_mm = geometry.thickness_along_normal(x, y) - profile.depth(x, y)
    _refuse_thin(float(residual_mm.min()), profile.max_depth_mm, field)


def _refuse_thin(residual_mm: float, depth_mm: float, field: str) -> None:
    if residual_mm <= 0:
        raise InputError(field, f"the ablation ({1e3 * depth_mm:.0f} um deep) is deeper than the cornea")
    if 1e3 * residual_mm < MIN_RESIDUAL_UM:
        raise InputError(field, f"leaves a residual bed of {1e3 * residual_mm:.0f} um < {MIN_RESIDUAL_UM:.0f} um "
                         f"(ablation {1e3 * depth_mm:.0f} um deep)")


def cut_parameters(grid, loaded_nodes, depth_fn, surface_z, iterations: int = 60) -> np.ndarray:
    """Column parameter zeta in [0, N_L] (N_L: no cut) where each loaded column meets the
    ablated surface z = surface_z(x, y) − depth_fn(x, y); by bisection (vectorised)."""
    nl = grid.params.n_layers
    P = np.asarray(loaded_nodes, dtype=float)[column_nodes(grid)]
    top = P[:, nl]
    s_top = surface_z(top[:, 0], top[:, 1])

    def gap(zeta):  # > 0 above the new surface (still to be removed)
        Y = point_on_columns(P, zeta)
        return Y[:, 2] + depth_fn(Y[:, 0], Y[:, 1]) - (surface_z(Y[:, 0], Y[:, 1]) - s_top + top[:, 2])

    zeta = np.full(len(P), float(nl))
    cut = depth_fn(top[:, 0], top[:, 1]) > 0
    if not cut.any():
        return zeta
    if np.any(gap(np.zeros(len(P)))[cut] >= 0):
        raise InputError("surgery.correction_D", "the ablation is deeper than the cornea")
    lo, hi = np.zeros(len(P)), zeta.copy()
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        above = gap(mid) > 0
        hi, lo = np.where(above, mid, hi), np.where(above, lo, mid)
    zeta[cut] = 0.5 * (lo + hi)[cut]
    return zeta


def ablate(grid, reference_nodes, loaded_nodes, depth_fn, surface_z) -> np.ndarray:
    """The ablated stress-free reference (grid order): each column cut where its loaded image
    meets the ablated surface (`cut_parameters`), nodes redistributed between posterior node
    and cut. Refuses a residual bed thinner than MIN_RESIDUAL_UM (measured loaded, along the
    column). For a rigid ablation (no mechanics) pass loaded_nodes = reference_nodes."""
    nl = grid.params.n_layers
    cols = column_nodes(grid)
    zeta = cut_parameters(grid, loaded_nodes, depth_fn, surface_z)
    loaded_cut = redistribute(np.asarray(loaded_nodes, dtype=float)[cols], zeta)
    residual = node_depths(grid, _scatter(cols, loaded_cut, len(grid.nodes)))[cols[:, 0]]
    cut = zeta < nl
    if cut.any():
        removed = node_depths(grid, loaded_nodes)[cols[:, 0]] - residual
        _refuse_thin(float(residual[cut].min()), float(removed.max()), "surgery.correction_D")
    return _scatter(cols, redistribute(np.asarray(reference_nodes, dtype=float)[cols], zeta), len(grid.nodes))


def _scatter(cols, column_points, n):
    out = np.empty((n, 3))
    out[cols] = column_points
    return out
