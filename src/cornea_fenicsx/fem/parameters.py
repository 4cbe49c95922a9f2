"""How the solid is discretised and loaded: the model's parameters (pure Python: a scene is
validated with them without loading dolfinx)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import InputError
from ..validation import require_choice, require_integer

MMHG_TO_MPA = 1.33322e-4
MODEL_KINDS = ("coupled", "ecm-only", "variance-based")
LIMBUS_KINDS = ("clamped", "pinned", "roller")
# the supports that fix the loaded surface's boundary, so the follower IOP is conservative and
# the tangent symmetric (CorneaModel.tangent_is_symmetric, tests/fem/test_tangent_symmetry.py)
SYMMETRIC_TANGENT_LIMBUS = ("clamped", "pinned")
ELEMENTS = ("q1", "q1-sri", "q2")


@dataclass(frozen=True)
class ModelParameters:
    """Which model and how the solid is discretised.

    kind: 'coupled' (the paper's CM: ECM + trusses), 'variance-based' (VB: ECM + two dispersed
    fibril families, paper App. B) or 'ecm-only' (verification).
    element: 'q1' (trilinear, the paper's), 'q1-sri' (trilinear with the volumetric energy
    under-integrated at the cell centre: selective reduced integration against volumetric
    locking, K/mu ~ 5e4 here) or 'q2' (triquadratic; continuum models only).
    quadrature_degree: 2 gives the paper's 2x2x2 Gauss rule on hexahedra (set explicitly:
    dolfinx's estimate for this energy is far higher); 'q2' uses at least 4 (3x3x3).
    """

    kind: str = "coupled"
    element: str = "q1"
    quadrature_degree: int = 2

    def __post_init__(self):
        require_choice(self.kind, "kind", MODEL_KINDS)
        require_choice(self.element, "element", ELEMENTS)
        require_integer(self.quadrature_degree, "quadrature_degree",
                        f"must be an integer 1..8 (got {self.quadrature_degree!r})", 1, 8)
        if self.element == "q2" and self.kind == "coupled":
            # trusses would join only the vertex dofs; the edge/face dofs hang on the ECM alone,
            # which is far too soft (mu ~ 1e-4 MPa) to carry the IOP: the step never converges
            raise InputError("element", "'q2' is for the continuum models (kind 'ecm-only'); "
                             "the coupled model needs 'q1' or 'q1-sri'")

    @property
    def degree(self) -> int:
        return 2 if self.element == "q2" else 1

    @property
    def solid_quadrature(self) -> int:
        return max(self.quadrature_degree, 4) if self.element == "q2" else self.quadrature_degree


def check_limbus(limbus: str) -> str:
    return require_choice(limbus, "limbus", LIMBUS_KINDS)
