"""Constitutive laws, pure numpy (MODEL.md §4, paper §2.3, Table 2 defaults): collagen fibrils,
proteoglycan crosslinks, the Mooney–Rivlin matrix, the variance-based fibres, damage. Their
UFL forms are in `fem` (ecm.py, fibres.py)."""

from .collagen import Collagen
from .crosslink import Crosslink
from .damage import DamageParameters
from .materials import Materials
from .mooney_rivlin import MooneyRivlinMatrix
from .variance_based import ConcentrationProfile, VarianceBasedFibres

__all__ = ["Collagen", "Crosslink", "DamageParameters", "Materials", "MooneyRivlinMatrix",
           "ConcentrationProfile", "VarianceBasedFibres"]
