"""All constitutive parameters of a scene in one place (Table 2 defaults)."""

from __future__ import annotations

from dataclasses import dataclass, field

from .collagen import Collagen
from .crosslink import Crosslink
from .mooney_rivlin import MooneyRivlinMatrix
from .variance_based import ConcentrationProfile, VarianceBasedFibres


@dataclass(frozen=True)
class Materials:
    """collagen, crosslink: the trusses of the coupled model; matrix: the ECM of every model;
    vb_fibres, dispersion: the two dispersed fibril families of the variance-based model and
    their von Mises concentration b(r)."""

    collagen: Collagen = field(default_factory=Collagen)
    crosslink: Crosslink = field(default_factory=Crosslink)
    matrix: MooneyRivlinMatrix = field(default_factory=MooneyRivlinMatrix)
    vb_fibres: VarianceBasedFibres = field(default_factory=VarianceBasedFibres)
    dispersion: ConcentrationProfile = field(default_factory=ConcentrationProfile)
