"""The stress-free (unloaded) configuration: the reference shape whose pressurisation to the
measured IOP reproduces the measured shape (paper §2.1 leaves it as future work).

A cornea is imaged under its in vivo IOP, so the measured geometry is a loaded state. The
backward-displacement fixed point (Sellier 2011; Bols et al. 2013) finds the unloaded one:

    X_0 = x_meas;  repeat: solve the forward problem on reference X_k to the IOP p,
                   x_k = X_k + u(X_k),  r_k = x_k − x_meas,  X_{k+1} = X_k − r_k,

i.e. X = G(X) = x_meas − u(X), until max over the anterior and posterior surface nodes of
|r_k| <= tolerance (1 µm by default). The plain iteration converges linearly (its rate is
about the size of the displacement gradient); Anderson acceleration (type II, memory m:
Walker & Ni 2011) extrapolates from the last m residuals and typically halves the number of
forward solves, Aitken's Δ² (Irons–Tuck) relaxation is the one-vector version. A proposed
reference that tangles a hexahedron, or whose forward solve fails, is replaced by the plain
step from the last solved reference (and the acceleration history cleared).

Every forward solve is the scene's own: its solver, load levels (the last one is p), cut-back
rules, limbus and materials, on the one dolfinx mesh whose node coordinates are overwritten in
place (`mesh.with_nodes`; the model, trusswork and truss reference lengths are rebuilt on the
moved mesh, the forms come from the JIT cache). Limbus nodes never move (u = 0 there) and
symmetry-plane nodes stay in their planes, so the unloaded mesh keeps the measured limbus.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, SolverFailure
from ..geometry.grid import min_scaled_jacobian
from .factories import build_model, make_solver
from .reference import scene_geometry

ACCELERATIONS = ("anderson", "aitken", "none")
UNLOAD_SCHEMA = "cornea-fenicsx/unload/1"
NODES_FILE, MSH_FILE, JSON_FILE, SCENE_FILE = ("unloaded_nodes.npz", "unloaded.msh", "unload.json",
                                               "unloaded-scene.toml")


@dataclass
class UnloadResult:
    """reference_nodes: the unloaded configuration (grid order, every rank) — the last reference
    solved, whose loaded shape met the tolerance if `converged`. mismatch_mm[k]: max over the
    surface nodes of |x_k − x_meas| after forward solve k (k = 0 on the measured shape itself)."""

    measured_nodes: np.ndarray
    reference_nodes: np.ndarray
    iop_mmHg: float
    levels_mmHg: list
    tolerance_mm: float
    acceleration: str
    converged: bool
    iterations: int                 # reference updates (forward solves − 1)
    mismatch_mm: list
    history: list = field(default_factory=list)
    wall_s: float = 0.0

    def as_dict(self) -> dict:
        X, x = self.reference_nodes, self.measured_nodes
        return {"iop_mmHg": self.iop_mmHg, "levels_mmHg": self.levels_mmHg,
                "tolerance_mm": self.tolerance_mm, "acceleration": self.acceleration,
                "converged": self.converged, "iterations": self.iterations,
                "forward_solves": len(self.history),
                "max_surface_mismatch_mm": self.mismatch_mm,
                "final_max_surface_mismatch_mm": self.mismatch_mm[-1] if self.mismatch_mm else 0.0,
                "max_node_shift_mm": float(np.max(np.linalg.norm(X - x, axis=1), initial=0.0)),
                "history": self.history, "wall_s": self.wall_s}


def forward_levels(scene, iop_mmHg: float | None = None) -> list[float]:
    """The load levels of a forward solve to iop_mmHg (default: the scene's last level): the
    scene's levels below it, then it. No levels for 0 mmHg (the reference is the solution)."""
    levels = scene.loading.levels()
    p = levels[-1] if iop_mmHg is None else float(iop_mmHg)
    if not np.isfinite(p) or p < 0:
        raise InputError("iop_mmHg", f"must be a finite IOP >= 0 mmHg (got {iop_mmHg!r})")
    return [] if p == 0 else [v for v in levels if v < p - 1e-12] + [p]


def surface_node_mask(grid) -> np.ndarray:
    s = grid.node_ijs[:, 2]
    return (s == 0) | (s == grid.params.n_layers)


class _Anderson:
    """Type-II Anderson mixing for X = G(X), f = G(X) − X, memory m (no damping)."""

    def __init__(self, memory: int):
        self.memory, self.dF, self.dG = memory, [], []
        self.prev = None

    def reset(self):
        self.dF, self.dG, self.prev = [], [], None

    def step(self, X, g) -> tuple[np.ndarray, str]:
        f = g - X
        if self.prev is not None:
            self.dF.append(f - self.prev[0])
            self.dG.append(g - self.prev[1])
            if len(self.dF) > self.memory:
                self.dF.pop(0)
                self.dG.pop(0)
        self.prev = (f, g)
        if not self.dF:
            return g, "plain"
        F = np.stack(self.dF, axis=1)
        gamma = np.linalg.lstsq(F, f, rcond=1e-12)[0]
        return g - np.stack(self.dG, axis=1) @ gamma, f"anderson({len(self.dF)})"


class _Aitken:
    """Irons–Tuck vector Aitken relaxation: X_{k+1} = X_k + w_k f_k."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.prev, self.omega = None, 1.0

    def step(self, X, g):
        f = g - X
        if self.prev is not None:
            df = f - self.prev
            denom = float(df @ df)
            if denom > 0:
                self.omega = -self.omega * float(self.prev @ df) / denom
        self.prev = f
        return X + self.omega * f, f"aitken({self.omega:.3g})"


class _Plain:
    def reset(self):
        pass

    def step(self, X, g):
        return g, "plain"


def accelerator(kind: str, memory: int):
    if kind not in ACCELERATIONS:
        raise InputError("--acceleration", f"must be one of {', '.join(ACCELERATIONS)} (got {kind!r})")
    if kind == "anderson":
        if not isinstance(memory, int) or memory < 1:
            raise InputError("--memory", f"must be an integer >= 1 (got {memory!r})")
        return _Anderson(memory)
    return _Aitken() if kind == "aitken" else _Plain()


def _forward_solver(scene, comm, cmesh, levels):
    """forward(X): u(X) in grid order on every rank (or None), why it failed, solve info."""
    from ..fem.mesh import with_nodes
    from ..solvers.stepping import LoadSteppingFailure, ramp

    def forward(X):
        model = build_model(scene, comm, cmesh=with_nodes(cmesh, X))
        solver = make_solver(scene, model)
        t = time.perf_counter()
        try:
            records = ramp(levels, model.set_iop_mmHg, solver, max_cutbacks=scene.solver.max_cutbacks,
                           max_substeps=scene.solver.max_substeps)
            u = comm.bcast(model.gather_displacement(), root=0)
            info = {"apex_displacement_mm": model.apex_displacement_mm(),
                    "solver_iterations": int(sum(r.iterations for r in records)),
                    "substeps": int(sum(r.substeps for r in records)),
                    "solve_wall_s": time.perf_counter() - t}
            return u, "", info
        except LoadSteppingFailure as err:
            return None, str(err), {}
        finally:
            solver.close()
            model.close()

    return forward


def _next_reference(forward, hexes, X, g, proposal, step_kind, history):
    """The first of the proposal, the plain step and the half step that is untangled and whose
    forward solve succeeds: (X, u, info, kind), or SolverFailure."""
    candidates = [(proposal, step_kind)]
    if step_kind != "plain":
        candidates.append((g, "plain (fallback)"))
    candidates.append((X + 0.5 * (g - X), "half step (fallback)"))
    why = ""
    for Xn, kind in candidates:
        if not min_scaled_jacobian(Xn, hexes) > 0:
            continue
        un, why, info = forward(Xn)
        if un is not None:
            return Xn, un, info, kind
    raise SolverFailure(f"unload: no forward solve succeeded from reference {len(history) - 1} "
                        f"(last: {why or 'tangled mesh'})")


def unload(scene, comm, iop_mmHg: float | None = None, tolerance_mm: float = 1e-3,
           max_iterations: int = 30, acceleration: str = "anderson", memory: int = 5,
           on_iteration=None, cmesh=None) -> UnloadResult:
    """The unloaded reference of the scene's geometry (taken as measured at iop_mmHg, default
    the scene's last load level). Raises SolverFailure if a forward solve on the measured shape
    fails; returns converged = False after max_iterations reference updates.

    on_iteration(record: dict) is called on every rank after every forward solve."""
    from ..fem.mesh import create, with_nodes

    t0 = time.perf_counter()
    if not (np.isfinite(tolerance_mm) and tolerance_mm > 0):
        raise InputError("--tolerance", f"must be a positive length (got {tolerance_mm!r})")
    if not isinstance(max_iterations, int) or max_iterations < 0:
        raise InputError("--max-iterations", f"must be an integer >= 0 (got {max_iterations!r})")
    accel = accelerator(acceleration, memory)
    levels = forward_levels(scene, iop_mmHg)
    if cmesh is None:
        cmesh = create(scene_geometry(scene), scene.resolved_mesh, comm)
    x_meas = np.array(cmesh.grid.nodes, dtype=float)
    surface = surface_node_mask(cmesh.grid)
    forward = _forward_solver(scene, comm, cmesh, levels)
    history, mismatch = [], []
    X = x_meas.copy()
    u, why, info = forward(X)
    if u is None:
        raise SolverFailure(f"forward solve on the measured geometry failed: {why}")
    step_kind = "measured"
    while True:
        err = np.linalg.norm(X + u - x_meas, axis=1)
        mismatch.append(float(err[surface].max(initial=0.0)))
        history.append({"forward_solve": len(history), "step": step_kind, "max_surface_mismatch_mm": mismatch[-1],
                        "max_node_mismatch_mm": float(err.max(initial=0.0)), **info})
        if on_iteration is not None:
            on_iteration(history[-1])
        if mismatch[-1] <= tolerance_mm or len(history) > max_iterations:
            break
        g = x_meas - u
        proposal, step_kind = accel.step(X.ravel(), g.ravel())
        proposal = comm.bcast(proposal.reshape(-1, 3) if comm.rank == 0 else None, root=0)
        X, u, info, step_kind = _next_reference(forward, cmesh.grid.hexes, X, g, proposal, step_kind, history)
        if "fallback" in step_kind:
            accel.reset()
    with_nodes(cmesh, X)
    return UnloadResult(x_meas, X, levels[-1] if levels else 0.0, levels, tolerance_mm, acceleration,
                        converged=mismatch[-1] <= tolerance_mm, iterations=len(history) - 1,
                        mismatch_mm=mismatch, history=history, wall_s=time.perf_counter() - t0)
