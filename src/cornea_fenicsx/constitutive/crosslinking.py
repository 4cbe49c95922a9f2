"""Corneal cross-linking (CXL: riboflavin + UV-A) as a stiffening field (docs/treatments.md).

A treated point (x, y, depth) gets its stiffness parameters multiplied by

    s_p(x, y, depth) = 1 + (f_p − 1) w(x, y, depth),   w = w_r(ρ) w_z(depth),   p in {k1, ε, μ1, μ2},

never K (like damage, MODEL.md §7: CXL stiffens the fibrils, their proteoglycan bridges and the
matrix, it does not change the tissue's compressibility). ρ is the in-plane distance from the
zone centre; w_r = 1 inside the zone, 0 outside, with a cosine edge of width `edge_width_mm`
centred on the zone's rim; w_z = 1 ("step") or exp(−depth/λ) ("exponential", the UV-A fluence
falling with depth) down to the treated depth, 0 below it. depth is the distance from the
anterior surface along the node column (`geometry.columns`), in the stress-free reference. The
field multiplies the damage factor (1 − d): a treated keratoconus. The VB model's fibre k1 takes
the collagen factor. Defaults and their sources: docs/assumptions.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .zone import CentredZone
from ..validation import is_finite, require, require_bool, require_choice, require_number

PROFILES = ("step", "exponential")
FACTORS = ("k1_factor", "epsilon_factor", "mu1_factor", "mu2_factor")


@dataclass(frozen=True)
class CrosslinkingParameters(CentredZone):
    """enabled: off by default. Zone: diameter and centre (mm); depth_um: treated depth from the
    anterior surface; profile 'step' | 'exponential' (decay_length_um λ); edge_width_mm: the
    smooth radial edge (0: a sharp rim); factors > 0 for collagen k1 (and the VB fibre k1),
    crosslink ε, matrix μ1, μ2."""

    enabled: bool = False
    zone_diameter_mm: float = 9.0
    centre_x_mm: float = 0.0
    centre_y_mm: float = 0.0
    depth_um: float = 300.0
    profile: str = "step"
    decay_length_um: float = 170.0
    edge_width_mm: float = 0.5
    k1_factor: float = 2.0
    epsilon_factor: float = 2.0
    mu1_factor: float = 2.0
    mu2_factor: float = 2.0

    def __post_init__(self):
        require_bool(self.enabled, "enabled")
        for name in ("zone_diameter_mm", "centre_x_mm", "centre_y_mm", "depth_um", "decay_length_um",
                     "edge_width_mm") + FACTORS:
            require(is_finite(getattr(self, name)), name, "must be a finite number")
        require_number(self.zone_diameter_mm, "zone_diameter_mm",
                       f"must be > 0 mm (got {self.zone_diameter_mm})", 0.0, lo_open=True)
        require_number(self.depth_um, "depth_um", f"must be > 0 um, from the anterior surface "
                       f"(got {self.depth_um})", 0.0, lo_open=True)
        require_choice(self.profile, "profile", PROFILES)
        require_number(self.decay_length_um, "decay_length_um",
                       f"must be > 0 um (got {self.decay_length_um})", 0.0, lo_open=True)
        require_number(self.edge_width_mm, "edge_width_mm",
                       f"must be in [0, zone_diameter_mm] (got {self.edge_width_mm})", 0.0, self.zone_diameter_mm)
        for name in FACTORS:
            value = getattr(self, name)
            require_number(value, name, f"must be > 0 (a stiffening factor; 1 = untreated; got {value})",
                           0.0, lo_open=True)

    @property
    def active(self) -> bool:
        return self.enabled

    @property
    def factors(self) -> dict:
        """{'k1': f, 'epsilon': f, 'mu1': f, 'mu2': f}."""
        return {name.removesuffix("_factor"): getattr(self, name) for name in FACTORS}

    def weight(self, x, y, depth_mm):
        """w in [0, 1] at reference points (numpy): radial zone times depth profile."""
        x, y, depth = (np.asarray(v, dtype=float) for v in (x, y, depth_mm))
        rho = np.hypot(x - self.centre_x_mm, y - self.centre_y_mm)
        radius, edge = 0.5 * self.zone_diameter_mm, self.edge_width_mm
        if edge > 0:
            t = np.clip((rho - (radius - 0.5 * edge)) / edge, 0.0, 1.0)
            radial = 0.5 * (1.0 + np.cos(np.pi * t))
        else:
            radial = (rho <= radius).astype(float)
        depth_um = 1e3 * depth
        inside = depth_um <= self.depth_um
        along = np.exp(-depth_um / self.decay_length_um) if self.profile == "exponential" else 1.0
        return radial * np.where(inside, along, 0.0)

    def factor(self, name: str, x, y, depth_mm):
        """s_name = 1 + (f_name − 1) w at reference points; name in 'k1', 'epsilon', 'mu1', 'mu2'."""
        f = self.factors[name]
        return 1.0 + (f - 1.0) * self.weight(x, y, depth_mm) if self.active else np.ones(np.shape(x))
