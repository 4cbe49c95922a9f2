"""Arc-length continuation (Riks, Crisfield): the equilibrium path through limit points of the
load, with the stability of each point from the inertia of the tangent. Options (pure Python),
the constraint's metric, the tangent's factorisation, limit-point detection and refinement,
the solver and its records."""

from ...exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "ArcLengthOptions": "options",
    "ArcMetric": "constraint",
    "TangentSystem": "tangent", "FactorisationFailed": "tangent",
    "LimitBracket": "stability", "classify": "stability",
    "ArcLengthSolver": "solver",
    "ArcStep": "records", "ArcTrace": "records", "LimitPoint": "records",
})
