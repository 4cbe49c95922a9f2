"""The trusswork, pure numpy: collagen fibrils and proteoglycan crosslinks from odd/even unit
cells (paper §2.2), the vectorised two-node truss element, and the single unit cell."""

from .truss import truss_energy, truss_forces_and_tangents, truss_state
from .trusswork import COLLAGEN, CROSSLINK, Trusswork, build_trusswork

__all__ = ["truss_energy", "truss_forces_and_tangents", "truss_state", "COLLAGEN", "CROSSLINK",
           "Trusswork", "build_trusswork"]
