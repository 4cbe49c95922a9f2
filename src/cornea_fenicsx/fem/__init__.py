"""The finite-element model in dolfinx: the gmsh mesh, the UFL forms of the continuum, the
boundary conditions, the custom truss assembly and the model that joins them."""

from ..exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "ModelParameters": "parameters", "MMHG_TO_MPA": "parameters",
    "CorneaMesh": "mesh", "create": "mesh", "with_nodes": "mesh", "FACET_TAGS": "mesh",
    "CorneaModel": "model", "TrussAssembler": "truss_assembly", "GridDofMap": "dofmap",
})
