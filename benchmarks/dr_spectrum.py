"""The spectrum the preconditioned dynamic relaxation sees, level by level (issue 20).

DR's iteration count is set by κ(M⁻¹K) and by how well its damping matches the slowest mode
(docs/dynamic-relaxation.md). For `mass = "multigrid"` M⁻¹ is one GAMG V-cycle B of the
tangent, so what matters is the spectrum of B K. This script solves each level of a scene by
Newton (MUMPS LU) and at its equilibrium u* estimates, by CG-Lanczos preconditioned by the
V-cycle (the DR's own options, `multigrid_mass.V_CYCLE_OPTIONS`), the extreme eigenvalues of

  B(u*) K(u*)      the V-cycle at the equilibrium: how good a preconditioner it can be there;
  B(u0) K(u*)      the V-cycle of the level's start state u0 (the previous equilibrium), the
                   mass DR actually relaxes the level with (mass_per_solve = true);
  B_d(u*) K(u*)    where the scene has damage: the V-cycle whose finest smoother also solves
                   the damaged region exactly (`damaged_region_solve`, DR's default).

From κ it gives the iterations the level would need at the optimum, critical damping of the
slowest mode (ω₀Δt = 2/√(safety κ), safety = 1.1: ln(1e10)/ω₀Δt iterations from ‖R⁰‖ to
1e-10 of it). Serial only: under MPI GAMG aggregates per partition and the spectrum moves.

    .venv/bin/python benchmarks/dr_spectrum.py [--cases healthy keratoconus] [--steps 150]
                                               [--plot-only]

Prints one line per level; writes benchmarks/out/dr_spectrum.csv and
docs/figures/dr_spectrum.png (both atomically).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, merge_csv, progress  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
FIGURE = ROOT / "docs" / "figures" / "dr_spectrum.png"
CASES = {"healthy": ROOT / "demos" / "healthy-inflation.toml",
         "keratoconus": ROOT / "demos" / "keratoconus.toml"}
FIELDS = ["case", "iop_mmHg", "newton_iterations", "lambda_min", "lambda_max", "kappa",
          "lambda_min_start_mass", "lambda_max_start_mass", "kappa_start_mass",
          "optimal_dr_iterations", "kappa_region"]
SAFETY = 1.1  # DynamicRelaxationOptions' default


def extreme_eigenvalues(K, P, steps: int, nullspace, region=None) -> tuple[float, float]:
    """(λ_min, λ_max) of B(P) K by `steps` CG-Lanczos steps, B the DR's V-cycle of P (with the
    damaged region's exact solve where `region`, an IS, is given); from a seeded random
    right-hand side, so a rerun gives the same numbers."""
    from petsc4py import PETSc

    from cornea_fenicsx.solvers import petsc_options
    from cornea_fenicsx.solvers.dynamic_relaxation.multigrid_mass import V_CYCLE_OPTIONS
    from cornea_fenicsx.solvers.dynamic_relaxation.region_smoother import solve_region_in_finest_smoother

    for mat in (K, P):
        mat.setNearNullSpace(nullspace)
    prefix = petsc_options.unique_prefix("dr_spectrum")
    ksp = PETSc.KSP().create(K.getComm())
    rng = PETSc.Random().create(K.getComm())
    b, x = K.createVecRight(), K.createVecRight()
    try:
        ksp.setOptionsPrefix(prefix)
        with petsc_options.scoped(prefix, V_CYCLE_OPTIONS):
            ksp.setFromOptions()
            ksp.setOperators(K, P)
            ksp.setComputeSingularValues(True)
            ksp.setTolerances(rtol=1e-30, atol=0.0, max_it=steps)
            ksp.setNormType(PETSc.KSP.NormType.NONE)
            if region is not None:
                ksp.setUp()
                solve_region_in_finest_smoother(ksp, region)
            rng.setSeed(20)
            rng.setInterval((-1.0, 1.0))
            b.setRandom(rng)
            x.set(0.0)
            ksp.solve(b, x)
        emax, emin = ksp.computeExtremeSingularValues()
        return float(emin), float(emax)
    finally:
        for obj in (ksp, rng, b, x):
            obj.destroy()


def run_case(case: str, steps: int) -> list[dict]:
    """The rows of one scene: its levels solved by Newton + LU, the spectra at each."""
    import cornea_fenicsx  # noqa: F401  (the MPI/PETSc bootstrap, before dolfinx)
    from mpi4py import MPI
    from petsc4py import PETSc

    from cornea_fenicsx.workflows.factories import build_model, make_solver
    from cornea_fenicsx.workflows.scene_io import load_scene

    scene = load_scene(CASES[case], ['solver.method="newton"', 'solver.newton.linear_solver="lu"'])
    model = build_model(scene, MPI.COMM_WORLD)
    newton = make_solver(scene, model)
    nullspace, _storage = model.rigid_body_modes()
    start_tangent, tangent = model.create_matrix(), model.create_matrix()
    dofs = model.damaged_dofs()  # (serial: all the region's dofs are this rank's)
    region = PETSc.IS().createGeneral(dofs.astype(PETSc.IntType), comm=PETSc.COMM_SELF) if len(dofs) else None
    rows = []
    try:
        for iop in scene.loading.levels():
            model.jacobian(model.state, start_tangent)  # the mass DR would start the level with
            model.set_iop_mmHg(iop)
            result = newton.solve_step()
            if not result.converged:
                progress(f"dr_spectrum: {case}: Newton did not converge at {iop} mmHg; stopping")
                break
            model.jacobian(model.state, tangent)
            lo, hi = extreme_eigenvalues(tangent, tangent, steps, nullspace)
            lo0, hi0 = extreme_eigenvalues(tangent, start_tangent, steps, nullspace)
            kappa = hi / lo
            lo_d, hi_d = extreme_eigenvalues(tangent, tangent, steps, nullspace, region) if region else (1.0, math.nan)
            rows.append({"case": case, "iop_mmHg": iop, "newton_iterations": result.iterations,
                         "lambda_min": lo, "lambda_max": hi, "kappa": kappa,
                         "lambda_min_start_mass": lo0, "lambda_max_start_mass": hi0,
                         "kappa_start_mass": hi0 / lo0,
                         "optimal_dr_iterations": round(math.log(1e10) * math.sqrt(SAFETY * kappa) / 2),
                         "kappa_region": hi_d / lo_d})
            r = rows[-1]
            print(f"{case:12s} {iop:5.1f} mmHg: lambda(BK) in [{lo:.3e}, {hi:.4f}], kappa {kappa:7.1f}; "
                  f"with the start state's V-cycle [{lo0:.3e}, {hi0:.4f}], kappa {r['kappa_start_mass']:7.1f}; "
                  f"optimal DR ~{r['optimal_dr_iterations']} iterations"
                  + (f"; with the region solve kappa {r['kappa_region']:.1f}" if region else ""), flush=True)
    finally:
        newton.close()
        for obj in (start_tangent, tangent, nullspace, region):
            if obj is not None:
                obj.destroy()
        model.close()
    return rows


def plot(path: Path, rows: list[dict]) -> None:
    """κ(BK) against the IOP, one line per case (the equilibrium's V-cycle and the start's)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    for colour, case in enumerate(CASES):
        pts = sorted((float(r["iop_mmHg"]), float(r["kappa"]), float(r["kappa_start_mass"]))
                     for r in rows if r["case"] == case)
        if not pts:
            continue
        iop, kappa, kappa0 = zip(*pts)
        ax.semilogy(iop, kappa, "o-", color=f"C{colour}", label=f"{case}: B(u*) K(u*)")
        ax.semilogy(iop, kappa0, "s--", color=f"C{colour}", ms=4, label=f"{case}: B(u0) K(u*)")
        region = sorted((float(r["iop_mmHg"]), float(r.get("kappa_region") or "nan"))
                        for r in rows if r["case"] == case)
        if any(math.isfinite(k) for _, k in region):
            ax.semilogy(*zip(*region), "^:", color=f"C{colour}", ms=5,
                        label=f"{case}: with the damaged region solved")
    ax.set(xlabel="IOP (mmHg)", ylabel="κ(BK), CG-Lanczos",
           title="the V-cycle mass's condition number, level by level")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    p.add_argument("--steps", type=int, default=150, help="CG-Lanczos steps per estimate (>= 10)")
    p.add_argument("--plot-only", action="store_true", help="redraw the figure from the CSV")
    args = p.parse_args(argv)
    if args.steps < 10:
        p.error("--steps must be >= 10")
    path = OUT / "dr_spectrum.csv"
    if args.plot_only:
        plot(FIGURE, list(csv.DictReader(path.open())))
        return
    OUT.mkdir(parents=True, exist_ok=True)
    rows = [row for case in args.cases for row in run_case(case, args.steps)]
    merged = merge_csv(path, rows, FIELDS, key=lambda r: (r["case"], str(float(r["iop_mmHg"]))))
    plot(FIGURE, merged)
    print(f"wrote {path} and {FIGURE}")


if __name__ == "__main__":
    main()
