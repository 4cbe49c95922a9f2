"""Masses that hold no assembled fine tangent: how well they precondition (issue 20, memory).

At 1M dofs the V-cycle DR peaks at ~0.95x Newton + GAMG's memory, because its V-cycle holds
the fine tangent and GAMG's hierarchy on it (docs/performance.md). A mass that needs neither
is a two-grid one: on the fine grid only the tangent's column blocks (the node columns
through the thickness, `CorneaModel.column_blocks`) and the tangent's action (matrix-free in
a production version); the coarse correction from the tangent of the same scene on the grid
of N_M / 2 (the grid is nested: coarse node (i, j, s) is fine node (2i, 2j, s)), solved by one
GAMG V-cycle. This script measures, before any of that is built, what such masses would buy:
it solves one level of the healthy scene by Newton + LU, builds the masses below at the
equilibrium, and estimates κ(BK) by CG-Lanczos (as `dr_spectrum.py`), with K the fine
tangent.

  v-cycle        the DR's mass today (multigrid_mass.V_CYCLE_OPTIONS): the reference
  column-block   the column blocks alone (mass = "block" without its scale)
  additive       ω D⁻¹ + P V_c Pᵀ: no fine product at all (D the column blocks, ω = 1)
  cheb1..cheb3   symmetric two-grid: Chebyshev(1, 2 or 3) smoothing with the column blocks
                 (fine products: the action), coarse V_c, the GAMG V-cycle of K_c
  cheb2-lu       the same with K_c solved exactly (shows what the V-cycle of K_c hides:
                 the re-discretised coarse tangent is softer than the Galerkin P^T K P)
  cheb2-galerkin the same with P^T K P solved exactly (the control; needs the fine K)

P and the injected state u_c(i, j, s) = u(2i, 2j, s) are the two-grid mass's own
(`fem/grid_transfer.GridTransfer`); K_c is the coarse model's tangent at that state. The fine operator is a counting shell around the
assembled K, so "products" is the number of tangent actions one application of B takes, the
cost a matrix-free fine level would pay. "mass MB" is what the mass holds in matrices:
GAMG's operators and interpolations (the fine tangent included for v-cycle), or the column
blocks' inverses, P and the coarse hierarchy.

    .venv/bin/python benchmarks/dr_two_grid.py [--sizes 40x3 80x3 120x5] [--iop 15]

Serial only (the masses are built from the assembled tangent of one rank). Prints one line per mass and size; writes
benchmarks/out/dr_two_grid.csv (atomically, merged with earlier sizes).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, merge_csv, progress  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
SCENE = ROOT / "demos" / "healthy-inflation.toml"
FIELDS = ["size", "dofs", "coarse_dofs", "mass", "lambda_min", "lambda_max", "kappa",
          "optimal_dr_iterations", "products", "apply_ms", "mass_MB"]
MASSES = ("v-cycle", "column-block", "additive", "cheb1", "cheb2", "cheb3", "cheb2-lu", "cheb2-galerkin")
STEPS_OF = {"cheb1": 1, "cheb3": 3}  # Chebyshev steps of the fine smoother (else 2)
SAFETY = 1.1  # DynamicRelaxationOptions' default
STEPS = 150


def _scene(n_meridian: int, n_layers: int, iop: float):
    from cornea_fenicsx.workflows.scene_io import load_scene

    return load_scene(SCENE, ['solver.method="newton"', 'solver.newton.linear_solver="lu"',
                              f"mesh.n_meridian={n_meridian}", f"mesh.n_layers={n_layers}",
                              f"loading.iop_mmHg=[{iop}]"])


class ColumnBlocks:
    """PCPython context: y = ω D⁻¹ x, D the tangent's column blocks (dense, inverted once)."""

    def __init__(self, K, block_ids: np.ndarray, omega: float = 1.0):
        ai, aj, av = K.getValuesCSR()
        ids = np.unique(block_ids, return_inverse=True)[1]
        counts = np.bincount(ids)
        if not np.all(counts == counts[0]):
            raise ValueError("column blocks of unequal size")
        m = int(counts[0])
        self.idx = np.argsort(ids, kind="stable").reshape(-1, m)  # (blocks, m) dofs
        slot = np.empty(len(ids), dtype=np.int64)
        slot[self.idx.ravel()] = np.tile(np.arange(m), len(self.idx))
        row = np.repeat(np.arange(len(ids)), np.diff(ai))
        same = ids[row] == ids[aj]
        D = np.zeros((len(self.idx), m, m))
        D[ids[row[same]], slot[row[same]], slot[aj[same]]] = av[same]
        self.inverse, self.omega = np.linalg.inv(D), omega

    @property
    def nbytes(self) -> int:
        return self.inverse.nbytes

    def apply(self, pc, x, y) -> None:
        y.getArray()[self.idx] = self.omega * np.einsum("bij,bj->bi", self.inverse, x.getArray(readonly=True)[self.idx])


class CountingOperator:
    """MatPython context: y = K x, counting the products (a matrix-free fine level's cost)."""

    def __init__(self, K):
        self.K, self.products = K, 0

    def mult(self, mat, x, y) -> None:
        self.products += 1
        self.K.mult(x, y)


def _matrix_MB(mats) -> float:
    """AIJ storage: 12 B a stored entry (value and column index), 4 B a row."""
    return sum(12 * m.getInfo()["nz_used"] + 4 * m.getSize()[0] for m in mats if m is not None) / 2**20


def _gamg_MB(pc) -> float:
    """GAMG's level operators and interpolations."""
    levels = pc.getMGLevels()
    mats = [pc.getMGSmoother(k).getOperators()[0] for k in range(levels)]
    mats += [pc.getMGInterpolation(k) for k in range(1, levels)]
    return _matrix_MB(mats)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=["40x3", "80x3", "120x5"],
                   help="N_MxN_L of the fine quarter grid (N_M divisible by 4)")
    p.add_argument("--iop", type=float, default=15.0, help="the level solved (mmHg, > 0)")
    args = p.parse_args(argv)
    sizes = []
    for size in args.sizes:
        try:
            n, nl = (int(v) for v in size.split("x"))
        except ValueError:
            p.error(f"--sizes: '{size}' is not N_MxN_L (e.g. 120x5)")
        if n % 4 or n < 8 or nl < 1 or nl % 2 == 0:
            p.error(f"--sizes: N_M must be a multiple of 4 (>= 8) and N_L odd (got {size})")
        sizes.append((n, nl))
    if not args.iop > 0:
        p.error("--iop must be > 0")
    OUT.mkdir(parents=True, exist_ok=True)
    rows = [row for n, nl in sizes for row in run_size(n, nl, args.iop)]
    path = merge_csv(OUT / "dr_two_grid.csv", rows, FIELDS, key=lambda r: (r["size"], r["mass"]))
    print(f"wrote {OUT / 'dr_two_grid.csv'} ({len(path)} rows)")


def run_size(n: int, nl: int, iop: float) -> list[dict]:
    """The rows of one fine grid: Newton to `iop`, both tangents, every mass's spectrum."""
    import cornea_fenicsx  # noqa: F401  (the MPI/PETSc bootstrap, before dolfinx)
    from mpi4py import MPI

    from cornea_fenicsx.fem.grid_transfer import GridTransfer
    from cornea_fenicsx.workflows.factories import build_model, make_solver

    if MPI.COMM_WORLD.size > 1:
        raise SystemExit("dr_two_grid.py is serial only")
    t0 = time.perf_counter()
    fine = build_model(_scene(n, nl, iop), MPI.COMM_WORLD)
    coarse = build_model(_scene(n // 2, nl, iop), MPI.COMM_WORLD)
    newton = make_solver(_scene(n, nl, iop), fine)
    held, transfer = [], None
    try:
        fine.set_iop_mmHg(iop)
        coarse.set_iop_mmHg(iop)
        if not newton.solve_step().converged:
            progress(f"dr_two_grid: {n}x{nl}: Newton did not converge at {iop} mmHg")
            return []
        transfer = GridTransfer(fine, coarse)  # the two-grid mass's own P and injection
        P = transfer.P
        xc = coarse.create_vector()
        transfer.coarse_state(fine.state, xc)
        coarse.set_state(xc)
        K, Kc = fine.create_matrix(), coarse.create_matrix()
        fine.jacobian(fine.state, K)
        coarse.jacobian(xc, Kc)
        (ns, _s), (nsc, _sc) = fine.rigid_body_modes(), coarse.rigid_body_modes()
        K.setNearNullSpace(ns)
        Kc.setNearNullSpace(nsc)
        held = [xc, K, Kc, ns, nsc]
        blocks = ColumnBlocks(K, fine.column_blocks())
        progress(f"dr_two_grid: {n}x{nl}: {K.getSize()[0]} dofs, coarse {Kc.getSize()[0]}, "
                 f"set up in {time.perf_counter() - t0:.1f} s")
        size = dict(size=f"{n}x{nl}", dofs=K.getSize()[0], coarse_dofs=Kc.getSize()[0])
        return [{**size, **spectrum(mass, K, Kc, P, blocks)} for mass in MASSES]
    finally:
        newton.close()
        for obj in held:
            obj.destroy()
        if transfer is not None:
            transfer.close()
        fine.close()
        coarse.close()


def spectrum(mass: str, K, Kc, P, blocks: ColumnBlocks) -> dict:
    """κ(BK) of one mass by CG-Lanczos from a seeded random right-hand side, the fine products
    and milliseconds per application of B, and the matrices B holds."""
    from petsc4py import PETSc

    from cornea_fenicsx.solvers import petsc_options

    counter = CountingOperator(K)
    A = PETSc.Mat().createPython(K.getSizes(), counter, comm=K.getComm())
    A.setUp()
    prefix = petsc_options.unique_prefix("dr_two_grid")
    ksp = PETSc.KSP().create(K.getComm())
    b, x = K.createVecRight(), K.createVecRight()
    rng = PETSc.Random().create(K.getComm())
    try:
        ksp.setOptionsPrefix(prefix)
        ksp.setType("cg")
        ksp.setOperators(A if mass != "v-cycle" else K)
        ksp.setComputeSingularValues(True)  # before the set-up, which allocates for it
        mass_MB = _set_up(ksp, prefix, mass, K, Kc, P, blocks)
        ksp.setTolerances(rtol=1e-30, atol=0.0, max_it=STEPS)
        ksp.setNormType(PETSc.KSP.NormType.NONE)
        rng.setSeed(20)
        rng.setInterval((-1.0, 1.0))
        b.setRandom(rng)
        x.set(0.0)
        ksp.solve(b, x)
        lo, hi = (float(v) for v in ksp.computeExtremeSingularValues()[::-1])
        counter.products = 0
        t = time.perf_counter()
        for _ in range(10):
            ksp.getPC().apply(b, x)
        apply_ms, products = 100.0 * (time.perf_counter() - t), counter.products / 10
    finally:
        for obj in (ksp, A, b, x, rng):
            obj.destroy()
    kappa = hi / lo
    row = dict(mass=mass, lambda_min=lo, lambda_max=hi, kappa=kappa,
               optimal_dr_iterations=round(math.log(1e10) * math.sqrt(SAFETY * kappa) / 2),
               products=products, apply_ms=apply_ms, mass_MB=mass_MB)
    print(f"{row['mass']:15s} λ(BK) in [{lo:.3e}, {hi:.4f}], κ {kappa:7.1f}, optimal DR "
          f"~{row['optimal_dr_iterations']} iterations a level; {products:.0f} fine products, "
          f"{apply_ms:.2f} ms an application; {mass_MB:.1f} MB of matrices", flush=True)
    return row


def _set_up(ksp, prefix: str, mass: str, K, Kc, P, blocks: ColumnBlocks) -> float:
    """Make ksp's PC the mass `mass`; the MB of matrices it holds."""
    from cornea_fenicsx.solvers import petsc_options
    from cornea_fenicsx.solvers.dynamic_relaxation.multigrid_mass import V_CYCLE_OPTIONS

    pc = ksp.getPC()
    if mass == "v-cycle":
        with petsc_options.scoped(prefix, V_CYCLE_OPTIONS):
            ksp.setFromOptions()
            ksp.setUp()
        return _gamg_MB(pc)
    if mass == "column-block":
        pc.setType("python")
        pc.setPythonContext(blocks)
        ksp.setUp()
        return blocks.nbytes / 2**20
    _two_grid(ksp, prefix, mass, K, Kc, P, blocks)
    coarse_ksp = pc.getMGCoarseSolve()
    gamg = coarse_ksp.getPC().getType() == "gamg"
    coarse_MB = _gamg_MB(coarse_ksp.getPC()) if gamg else _matrix_MB([coarse_ksp.getOperators()[0]])
    return blocks.nbytes / 2**20 + _matrix_MB([P]) + coarse_MB


def _two_grid(ksp, prefix: str, mass: str, K, Kc, P, blocks: ColumnBlocks) -> None:
    """PCMG on two levels: the fine smoother (none but D⁻¹ for "additive", else Chebyshev on the
    column blocks) and the coarse solve (one V-cycle of K_c, or LU of K_c or of P^T K P)."""
    from cornea_fenicsx.solvers import petsc_options
    from cornea_fenicsx.solvers.dynamic_relaxation.two_grid_mass import COARSE_OPTIONS
    from petsc4py import PETSc

    pc = ksp.getPC()
    pc.setType("mg")
    pc.setMGLevels(2)
    pc.setMGType(PETSc.PC.MGType.ADDITIVE if mass == "additive" else PETSc.PC.MGType.MULTIPLICATIVE)
    pc.setMGInterpolation(1, P)
    coarse = pc.getMGCoarseSolve()
    if mass == "cheb2-galerkin":
        Kc = K.ptap(P)  # constrained coarse dofs (zero columns of P): 1 on the diagonal
        unit = Kc.getDiagonal()
        unit.array[:] = np.where(unit.array == 0.0, 1.0, 0.0)
        Kc.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        Kc.setDiagonal(unit, addv=PETSc.InsertMode.ADD)
        coarse.setOperators(Kc)  # (the coarse KSP keeps its reference)
        for obj in (Kc, unit):
            obj.destroy()
    else:
        coarse.setOperators(Kc)
    if mass in ("cheb2-lu", "cheb2-galerkin"):
        coarse.setType("preonly")
        coarse.getPC().setType("lu")
    else:
        with petsc_options.scoped(coarse.getOptionsPrefix(), COARSE_OPTIONS):  # the shipped mass's
            coarse.setFromOptions()
    smoother = pc.getMGSmoother(1)
    smoother.setOperators(ksp.getOperators()[0], K)
    if mass == "additive":
        smoother.setType("richardson")
        smoother.setTolerances(max_it=1)
    else:
        smoother.setType("chebyshev")
        smoother.setTolerances(max_it=STEPS_OF.get(mass, 2))
        with petsc_options.scoped(smoother.getOptionsPrefix(), {"ksp_chebyshev_esteig": "0,0.1,0,1.1"}):
            smoother.setFromOptions()
    smoother.setNormType(PETSc.KSP.NormType.NONE)
    smoother.getPC().setType("python")
    smoother.getPC().setPythonContext(blocks)
    ksp.setUp()


if __name__ == "__main__":
    main()
