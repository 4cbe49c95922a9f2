"""Dynamic relaxation (MODEL.md §6, paper §2.4.4): options, the fictitious mass (its block
layout, the CFL mass), the generic solver on PETSc vectors and its load-step adapter."""

from ...exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "DynamicRelaxationOptions": "options",
    "BlockLayout": "block_layout",
    "cfl_mass_vector": "cfl",
    "FictitiousMass": "mass", "NonFiniteTangent": "mass",
    "DynamicRelaxation": "solver", "DRResult": "solver",
    "RelaxationStepSolver": "step_solver",
})
