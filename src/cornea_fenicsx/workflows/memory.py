"""Peak memory of a command, predicted from the mesh size alone (pure Python: nothing is
allocated, neither dolfinx nor PETSc is loaded), and the guard that refuses a mesh too large
for the machine with one line instead of a MemoryError or the kernel's OOM killer.

The model is a fit to the peak resident set sizes of `/usr/bin/time -v cornea run` (one load
step, no outputs) on this 2-core, 24 GiB machine, 9k to 231k dofs, and of docs/performance.md's
scale runs (255k and 1M dofs):

    peak = ranks BASE + MARGIN (1 + RANK_DUPLICATION [ranks > 1]) work,
    work = dofs (PER_DOF[element, solver] + [LU] LU_FILL b sqrt(m)) + PER_TRUSS trusses

PER_DOF: the assembled tangent, vectors and, for GMRES + GAMG, its hierarchy; dynamic
relaxation assembles the tangent but keeps no factor. MUMPS's LU fill grows with the
separators of the nearly two-dimensional plate: b = 3 (N_L + 1) dofs per through-thickness
node column (triquadratic: 3 (2 N_L + 1)) times sqrt(m), m = sqrt(in-plane nodes) the nodes
along a side of the part solved. 'q2' couples 125 instead of 27 nodes per vertex: a larger
PER_DOF. 'coupled' adds its trusses, counted 16 per cell (each stored with its tangent
blocks). The fit leaves the measurements 1.0-1.43x below the estimate (MARGIN 1.15, BASE
over the measured 0.12 GiB); tests/workflows/test_memory_guard.py holds the figures.
Refitted on 2026-12-20, once the truss tangent was evaluated in chunks (fem/truss_assembly.py):
the coupled runs peak lower (255k dofs, GMRES + GAMG: 1.01 GiB against 1.86 before; 1M: 3.83
against 7.00), and a truss now costs ~200 B instead of ~1 kB. The truss-free rows (ecm-only,
VB, q2) kept their figures: the change does not touch them. The 'dynamic-relaxation' rows are
of its default Gershgorin mass; with the V-cycle mass DR peaks ~1.6x below the estimate.

The limit is MemAvailable of /proc/meminfo, or the cgroup's memory limit if smaller; the
environment variable CORNEA_MEMORY_LIMIT_GIB replaces it ('inf' disables the guard)."""

from __future__ import annotations

import math
import os
import socket
from dataclasses import dataclass
from types import SimpleNamespace

from ..errors import InputError
from ..geometry.reference_nodes import expected_node_count

GIB = float(2**30)
LIMIT_ENV = "CORNEA_MEMORY_LIMIT_GIB"

BASE = 0.15 * GIB            # python + dolfinx + PETSc + MPI of one rank (measured 0.12 GiB)
MARGIN = 1.15
PER_DOF = {                  # bytes per dof (LU: without its fill)
    ("q1", "lu"): 6.0e3, ("q1", "gmres-gamg"): 2.8e3, ("q1", "dynamic-relaxation"): 4.2e3,
    ("q2", "lu"): 9.0e3, ("q2", "gmres-gamg"): 4.5e3, ("q2", "dynamic-relaxation"): 4.5e3,
}
LU_FILL = 38.0               # bytes per dof per b sqrt(m), MUMPS
PER_TRUSS = 200.0            # bytes per truss of 'coupled' (16 per cell counted)
RANK_DUPLICATION = 0.40      # under MPI: ghosts, halo copies, the larger rank counted twice (GAMG on 2 ranks: 1.68x the serial peak)
# Beyond this many dofs (of the part solved) GMRES + GAMG solves faster than the direct solver.
# benchmarks/scale.py (1 rank, one level to 15 mmHg, docs/performance.md): LU ~ N^1.13 and
# GAMG ~ N^0.93 cross at 81k dofs; measured, LU is 1.13x faster at 67k and GAMG 1.12x at 133k
ITERATIVE_ABOVE_DOFS = 100_000
GRID_BASE = 0.1 * GIB        # `cornea mesh` / `cornea export`: python + numpy (measured 0.12 GiB)
GRID_PER_CELL = 2.9e3        # bytes per hexahedron: nodes, hexes, facets, trusses, quality (2.5e3 measured)


@dataclass(frozen=True)
class MeshSize:
    nodes: int      # of the element's (triquadratic for 'q2') nodes, in the part solved
    dofs: int
    cells: int
    trusses: int
    column_dofs: int  # b: dofs of one through-thickness node column
    side: float       # m: nodes along a side of the part, sqrt(in-plane nodes)


def _part_cells(n_meridian: int, n_layers: int, symmetry: str) -> int:
    half = n_meridian // 2
    per_layer = {"half": half * n_meridian, "quarter": half * half}.get(symmetry, n_meridian**2)
    return per_layer * n_layers


def mesh_size(n_meridian: int, n_layers: int, symmetry: str, kind: str = "coupled",
              element: str = "q1") -> MeshSize:
    """Counts of the part solved ('auto' symmetry counted as 'full'): pure arithmetic."""
    sym = symmetry if symmetry in ("half", "quarter") else "full"
    order = 2 if element == "q2" else 1
    grid = SimpleNamespace(n_meridian=order * n_meridian, n_layers=order * n_layers, symmetry=sym)
    nodes = expected_node_count(grid)
    column = order * n_layers + 1
    cells = _part_cells(n_meridian, n_layers, sym)
    trusses = 16 * cells if kind == "coupled" else 0
    side = math.sqrt(nodes / column) if nodes < 2**1000 else math.inf  # (beyond: no float)
    return MeshSize(nodes, 3 * nodes, cells, trusses, 3 * column, side)


def _float(value) -> float:
    """`value` as a float, inf for an integer too large for one (N_M is not bounded above)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def solver_key(method: str, linear_solver: str) -> str:
    """The fit's solver: 'direct' and 'ldlt' are counted as 'lu' (not refitted: LDLᵀ's factor has
    half LU's entries, docs/performance.md, so for it the estimate is an upper bound). 'auto'
    must have been resolved (`choose_linear_solver`)."""
    if method == "dynamic-relaxation":
        return "dynamic-relaxation"
    if method == "arc-length":  # it factors the tangent (LDLᵀ or LU) whatever Newton's option says
        return "lu"
    return "lu" if linear_solver in ("direct", "ldlt") else linear_solver


@dataclass(frozen=True)
class SolverChoice:
    linear_solver: str  # what Newton factors or iterates with ('auto' resolved)
    why: str


def choose_linear_solver(scene, comm=None) -> SolverChoice:
    """Newton's linear solver for `scene` on this machine: a named one is kept; 'auto' takes the
    direct solver up to ITERATIVE_ABOVE_DOFS dofs where its predicted peak fits the memory
    available, else GMRES + GAMG (the faster beyond that size, and the one that fits). Under MPI
    the machine with the least room decides, on every rank alike."""
    named = scene.solver.newton.linear_solver
    if scene.solver.method != "newton" or named != "auto":
        return SolverChoice(named, "named in the scene")
    local, ranks = _node_share(comm)
    direct, size = scene_estimate(scene, ranks, "lu")
    need, limit = direct * local / ranks, available_bytes()
    if comm is not None and comm.size > 1:
        _, need, limit = max(comm.allgather((need / limit if limit > 0 else math.inf, need, limit)))
    if need > limit:
        return SolverChoice("gmres-gamg", f"auto: the direct solver would need ~{gib_text(need)} GiB "
                            f"of {_limit_text(limit)} GiB")
    if size.dofs > ITERATIVE_ABOVE_DOFS:
        return SolverChoice("gmres-gamg", f"auto: {size.dofs:,} dofs, above the {ITERATIVE_ABOVE_DOFS:,} "
                            "beyond which GMRES + GAMG is the faster (docs/performance.md)")
    return SolverChoice("direct", f"auto: {size.dofs:,} dofs, and the direct solver's ~{gib_text(need)} GiB "
                        f"fits ({_limit_text(limit)} GiB)")


def estimate_bytes(size: MeshSize, element: str = "q1", solver: str = "lu", ranks: int = 1) -> float:
    """Peak bytes of a solve over all `ranks` (solver: 'lu', 'gmres-gamg' or 'dynamic-relaxation')."""
    per_dof = PER_DOF[("q2" if element == "q2" else "q1", solver)]
    if solver == "lu":
        per_dof += LU_FILL * size.column_dofs * math.sqrt(size.side)
    work = _float(size.dofs) * per_dof + _float(size.trusses) * PER_TRUSS
    return ranks * BASE + MARGIN * (1.0 + RANK_DUPLICATION * (ranks > 1)) * work


def estimate_grid_bytes(size: MeshSize) -> float:
    """Peak bytes of building the numpy grid and trusswork alone (`cornea mesh`, `cornea export`)."""
    return GRID_BASE + _float(size.cells) * GRID_PER_CELL


def scene_estimate(scene, ranks: int = 1, solver: str | None = None) -> tuple[float, MeshSize]:
    """(peak bytes, size) of solving `scene` (its resolved mesh) on `ranks` ranks, with the fit's
    `solver` (default: the scene's; 'auto' counted as the GMRES + GAMG it may fall back to)."""
    mesh, model = scene.resolved_mesh, scene.model
    size = mesh_size(mesh.n_meridian, mesh.n_layers, mesh.symmetry, model.kind, model.element)
    if solver is None:
        named = scene.solver.newton.linear_solver
        solver = solver_key(scene.solver.method, "gmres-gamg" if named == "auto" else named)
    return estimate_bytes(size, model.element, solver, ranks), size


# --- the limit -----------------------------------------------------------------------------


def _read_number(path: str) -> float | None:
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    return float(text) if text.isdigit() else None  # cgroup v2 'max': no limit


def _meminfo_available() -> float | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def available_bytes() -> float:
    """The memory a run may use on this machine (inf when it cannot be told)."""
    override = os.environ.get(LIMIT_ENV, "").strip()
    if override:
        try:
            gib = float(override)
        except ValueError:
            gib = math.nan
        if not gib > 0:  # (also NaN)
            raise InputError(LIMIT_ENV, f"must be a number of GiB > 0, or inf (got {override!r})")
        return gib * GIB
    limits = [_meminfo_available(), _read_number("/sys/fs/cgroup/memory.max"),
              _read_number("/sys/fs/cgroup/memory/memory.limit_in_bytes")]
    limits = [v for v in limits if v is not None and v < 2**60]  # (cgroup v1's 'no limit' is ~2^63)
    return min(limits, default=math.inf)


# --- the guard -----------------------------------------------------------------------------


def gib_text(nbytes: float) -> str:
    return f"{nbytes / GIB:.2g}"


def _limit_text(nbytes: float) -> str:
    return f"{nbytes / GIB:.3g}"


def require_fits(need: float, limit: float, what: str, advice: str) -> None:
    """InputError('mesh', ...) when `need` bytes exceed `limit`; one line with both figures."""
    if need > limit:
        raise InputError("mesh", f"{what} needs about {gib_text(need)} GiB, more than the "
                         f"{_limit_text(limit)} GiB available; {advice}")


def _node_share(comm) -> tuple[int, int]:
    """(ranks on this machine, ranks in all) of communicator `comm` (None: a serial command)."""
    if comm is None or comm.size == 1:
        return 1, 1
    hosts = comm.allgather(socket.gethostname())
    return hosts.count(socket.gethostname()), comm.size


@dataclass(frozen=True)
class MemoryCheck:
    need: float   # bytes, this machine's share of the run
    limit: float  # bytes available on this machine (inf: unknown or no limit)

    def describe(self) -> str:
        """'memory ~0.4 GiB of 22.1 GiB' (the `cornea check` line's part)."""
        if math.isinf(self.limit):
            return f"memory ~{gib_text(self.need)} GiB"
        return f"memory ~{gib_text(self.need)} GiB of {_limit_text(self.limit)} GiB"


def check_scene_memory(scene, comm=None) -> MemoryCheck:
    """Refuse (InputError naming 'mesh') a scene whose solve would not fit this machine's
    memory. Under MPI every rank computes its machine's share of the run, and all ranks
    refuse together (the worst machine decides), so none is left waiting in a collective."""
    local, ranks = _node_share(comm)
    chosen = choose_linear_solver(scene, comm).linear_solver  # 'auto': what will run
    total, _ = scene_estimate(scene, ranks, solver_key(scene.solver.method, chosen))
    need, limit = total * local / ranks, available_bytes()
    if comm is not None and comm.size > 1:
        _, need, limit = max(comm.allgather((need / limit if limit > 0 else math.inf, need, limit)))
    mesh = scene.resolved_mesh
    advice = "use a coarser mesh, a symmetric part"
    if solver_key(scene.solver.method, chosen) == "lu":
        advice += ', solver.newton.linear_solver = "gmres-gamg"'
    require_fits(need, limit, f"N_M={mesh.n_meridian}, N_L={mesh.n_layers} ({mesh.symmetry})",
                 advice + " or more nodes")
    return MemoryCheck(need, limit)


def check_grid_memory(n_meridian: int, n_layers: int, symmetry: str) -> MemoryCheck:
    """Refuse a grid (`cornea mesh`, `cornea export`) that would not fit in memory."""
    need = estimate_grid_bytes(mesh_size(n_meridian, n_layers, symmetry))
    limit = available_bytes()
    require_fits(need, limit, f"N_M={n_meridian}, N_L={n_layers} ({symmetry})",
                 "use a coarser mesh or a symmetric part")
    return MemoryCheck(need, limit)
