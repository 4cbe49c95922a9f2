"""Nonlinear solvers for the load-stepped quasi-static problem (MODEL.md §6): IOP load stepping
with cut-backs, Newton (PETSc SNES), dynamic relaxation and arc-length continuation (through
limit points). They see a model only through `protocol.Model`."""

from ..exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "Model": "protocol",
    "NewtonOptions": "newton_options", "NewtonSolver": "newton",
    "StepResult": "stepping", "LevelRecord": "stepping", "LoadSteppingFailure": "stepping",
    "LinearPredictor": "stepping", "ramp": "stepping",
    "DynamicRelaxationOptions": "dynamic_relaxation.options",
    "DynamicRelaxation": "dynamic_relaxation.solver", "DRResult": "dynamic_relaxation.solver",
    "RelaxationStepSolver": "dynamic_relaxation.step_solver",
    "ArcLengthOptions": "arc_length.options", "ArcLengthSolver": "arc_length.solver",
    "ArcStep": "arc_length.records", "ArcTrace": "arc_length.records", "LimitPoint": "arc_length.records",
})
