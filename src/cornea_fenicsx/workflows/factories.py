"""The objects a workflow solves with, built from a scene: the model on its mesh and the load-step
solver of its method; and the versions a result records."""

from __future__ import annotations

import dataclasses
import platform

from .. import __version__
from ..errors import InputError
from .reference import scene_geometry
from .scene import Scene


def build_model(scene: Scene, comm, cmesh=None):
    """The scene's `fem.CorneaModel`, on its mesh (the biconic, an elevation fit or reference
    nodes: workflows/reference.py) or on `cmesh` if given (e.g. a moved mesh, unload.py).
    The caller closes it."""
    from ..fem.mesh import create
    from ..fem.model import CorneaModel

    if scene.surgery.active:  # a new geometry: treat.py builds it (ablated reference nodes)
        raise InputError("surgery.kind", f"'{scene.surgery.kind}' changes the cornea's geometry: run the "
                         "scene with `cornea treat` (unload, ablate, reload)")
    if cmesh is None:
        cmesh = create(scene_geometry(scene), scene.resolved_mesh, comm)
    return CorneaModel(cmesh, scene.materials, scene.model, limbus=scene.loading.limbus,
                       damage=scene.damage, crosslinking=scene.crosslinking)


def make_solver(scene: Scene, model, monitor=None, linear_solver: str | None = None):
    """The scene's solver (Newton or dynamic relaxation, stepped through the levels; or the
    arc-length path-follower) on `model`; the caller closes it."""
    if scene.solver.method == "arc-length":
        from .path import arc_length_solver
        return arc_length_solver(scene, model)
    if scene.solver.method == "newton":
        from ..solvers.newton import NewtonSolver
        from .memory import choose_linear_solver

        options = scene.solver.newton
        if options.linear_solver == "auto":  # linear_solver: the caller's resolution of it
            chosen = linear_solver or choose_linear_solver(scene, model.comm).linear_solver
            options = dataclasses.replace(options, linear_solver=chosen)
        return NewtonSolver(model, options, predictor=scene.solver.predictor)
    from ..solvers.dynamic_relaxation.step_solver import RelaxationStepSolver
    options = scene.solver.dynamic_relaxation
    return RelaxationStepSolver(model, options, monitor=monitor, predictor=scene.solver.predictor,
                                two_grid=two_grid_levels(scene, model) if options.mass == "two-grid" else None)


def two_grid_levels(scene: Scene, model):
    """The coarse level of DR's two-grid mass: the scene's model on the grid of N_M / 2 whose
    nodes are `model`'s (2i, 2j, s), and the transfer between them (fem/grid_transfer.py)."""
    from ..fem.grid_transfer import TwoGridLevels, coarse_mesh

    return TwoGridLevels(model, build_model(scene, model.comm, cmesh=coarse_mesh(model.cmesh)))


def versions() -> dict:
    import dolfinx
    from petsc4py import PETSc

    return {"cornea_fenicsx": __version__, "dolfinx": dolfinx.__version__,
            "petsc": ".".join(map(str, PETSc.Sys.getVersion())), "python": platform.python_version()}
