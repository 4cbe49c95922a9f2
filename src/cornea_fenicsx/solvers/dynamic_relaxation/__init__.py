"""Dynamic relaxation (MODEL.md §6, paper §2.4.4): options, the block layout of the block mass,
the CFL mass, the generic solver on PETSc vectors and its load-step adapter."""

from ...exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "DynamicRelaxationOptions": "options",
    "BlockLayout": "block_layout",
    "cfl_mass_vector": "cfl",
    "DynamicRelaxation": "solver", "DRResult": "solver", "NonFiniteTangent": "solver",
    "RelaxationStepSolver": "step_solver",
})
