"""Keratoconus as a damage field (paper §3.3, MODEL.md §7).

d(X) = d_max max(0, 1 - rho^2 / R_d^2), rho the in-plane distance from the cone centre
(default 1 mm inferior on the SI meridian). The stiffness parameters k1, epsilon, mu1, mu2
(and the VB k1) are multiplied by (1 - d); the bulk modulus K never is. R_d is not given in
the paper: 2.5 mm (a 5 mm cone) by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .zone import CentredZone
from ..validation import is_finite, require, require_integer, require_number


@dataclass(frozen=True)
class DamageParameters(CentredZone):
    """d_max in [0, 1) (0: healthy), radius_mm > 0, cone centre (centre_x_mm, centre_y_mm)."""

    d_max: float = 0.0
    radius_mm: float = 2.5
    centre_x_mm: float = 0.0
    centre_y_mm: float = -1.0
    # 0: the damage is there from the start; N >= 1: a damage progression, pressurised without
    # damage, then the severity raised to this field in N steps at the last IOP
    # (workflows/progression.py)
    progression_steps: int = 0

    def __post_init__(self):
        for name in ("d_max", "radius_mm", "centre_x_mm", "centre_y_mm"):
            require(is_finite(getattr(self, name)), name, "must be a finite number")
        require_number(self.d_max, "d_max", f"must be in [0, 1] (got {self.d_max})", 0.0, 1.0)
        require_number(self.radius_mm, "radius_mm", f"must be > 0 mm (got {self.radius_mm})", 0.0, lo_open=True)
        require_integer(self.progression_steps, "progression_steps",
                        f"must be an integer in 0..1000 (got {self.progression_steps!r})", 0, 1000)
        require(self.progression_steps == 0 or self.d_max > 0, "progression_steps",
                "a damage progression needs d_max > 0 (the severity it grows to)")

    @property
    def active(self) -> bool:
        return self.d_max > 0.0

    def at(self, x, y):
        """d at in-plane points (numpy)."""
        rho2 = (np.asarray(x) - self.centre_x_mm) ** 2 + (np.asarray(y) - self.centre_y_mm) ** 2
        return self.d_max * np.maximum(0.0, 1.0 - rho2 / self.radius_mm**2)
