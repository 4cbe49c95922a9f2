"""Keratoconus, CM against VB: which unpublished input moves the CM/VB apex ratio and the
local thinning (issue 19, docs/keratoconus.md).

One at a time around the paper-faithful baseline (demos/keratoconus.toml and
demos/keratoconus-vb.toml: damage radius 2.5 mm, VB k1, k2 refitted to CM, b(x) = 1.97 -> 5.33,
damage on k1, epsilon, mu1, mu2, N_M = 26, q1), at 15 mmHg, half model, load control (Newton):
  radius     damage radius 1.5, 2.0, 3.0, 3.5 mm                        (CM and VB)
  table2     VB with Table 2's k1 = 0.2 MPa, k2 = 510                   (VB only)
  dispersion b_centre, b_limbus x 0.7 and x 1.3                         (VB only)
  targets    damage on the fibres only: k1, epsilon (CM), k1 (VB)       (CM and VB)
  n_meridian N_M = 20, 32                                               (CM and VB)
  element    q1-sri                                                     (CM and VB)
then `combos`, the combinations closest to the paper (CM/VB ~ 1.07, CM thinning > VB's),
`locking`, the VB apex (keratoconus, half; healthy, quarter) at N_M = 20, 26, 32, 38 with q1,
q1-sri (and q2 at 26), and `healthy`, the rms distance of the healthy VB curves (refit, Table 2)
from CM's at 1.5-15 mmHg. Every case also solves its inputs without damage (quarter), giving
the healthy CM/VB and the "excess" the damage adds.

"Local thinning" is keratoconus_study.thinning's max_thinning_um: the largest drop of the x = 0
columns' thickness along the SI meridian, reference minus deformed.

"Damage on the fibres only" has no scene key (the damage factor 1 - d multiplies k1, epsilon,
mu1 and mu2 together, constitutive/damage.py); it is emulated here by building the model with
the ECM's isochoric part unscaled (`fibres_only_damage`), the trusses' and VB fibres' damage
untouched.

Every run is cached in OUT/runs.json (and its final displacement in OUT/u/*.npy), so a rerun
only solves what is missing. Writes OUT/keratoconus_sensitivity.csv, OUT/keratoconus_vb_locking.csv, OUT/keratoconus_vb_healthy_rms.csv,
OUT/keratoconus_sensitivity.png, OUT/fig9_closest.png, OUT/thickness_closest.png; with --figures DIR
copies of the CSVs and PNGs into DIR (docs/figures).

Usage: python demos/keratoconus_sensitivity.py [--out DIR] [--quick] [--only GROUP ...] [--figures DIR]
  --quick: N_M = 10 (the N_M cases 8, 12; locking 8-14), for a smoke run or the test
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

import cornea_fenicsx  # noqa: F401  (orders MPI before dolfinx)
from mpi4py import MPI

from cornea_fenicsx.results import files as out
from cornea_fenicsx.workflows.run import Job
from cornea_fenicsx.workflows.scene_io import load_scene

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import keratoconus_study as study  # noqa: E402  (si_columns, thinning, plot_profiles)

SCENES = {"CM": "keratoconus.toml", "VB": "keratoconus-vb.toml", "CM healthy": "healthy-inflation.toml",
          "VB healthy": "healthy-vb.toml", "VB healthy Table 2": "healthy-vb-table2.toml"}
HEALTHY_LEVELS = [1.5, 3.0, 4.5, 6.0, 7.5, 9.0, 10.5, 12.0, 13.5, 15.0]  # the VB refit's levels
LEVELS = [5.0, 10.0, 15.0]  # load control to 15 mmHg; the result at 15 does not depend on the path
NO_OUTPUTS = ["output.fields=false", "output.plots=false", "output.clinical=false", "output.mirror=false"]
TABLE2 = ["materials.vb_fibres.k1_MPa=0.2", "materials.vb_fibres.k2=510.0"]
B_CENTRE, B_LIMBUS = 1.97, 5.33  # materials.dispersion defaults (docs/assumptions.md)
PAPER_RATIO = 1.07
GROUPS = ("radius", "table2", "dispersion", "targets", "n_meridian", "element", "combos", "locking", "healthy")


@contextlib.contextmanager
def fibres_only_damage():
    """Build models whose damage leaves the ECM's mu1, mu2 alone: the isochoric Mooney-Rivlin
    energy and stress are called without the damage scale (fem/forms.py passes it; the trusses'
    area scale and the VB fibres' k1 scale are separate and stay damaged). Emulation only: the
    scene has no key for which parameters the damage scales."""
    from cornea_fenicsx.fem import ecm

    energy, stress = ecm.isochoric_energy, ecm.isochoric_stress
    ecm.isochoric_energy = lambda law, F, scale=1.0: energy(law, F)
    ecm.isochoric_stress = lambda law, F, scale=1.0: stress(law, F)
    try:
        yield
    finally:
        ecm.isochoric_energy, ecm.isochoric_stress = energy, stress


def cases(n_base: int, groups) -> list[dict]:
    """The study's cases: name, group, value, and per model (CM, VB) the scene overrides or None
    (that model is the baseline's); `fibres_only`: the damage spares mu1, mu2."""
    n_lo, n_hi = (n_base - 6, n_base + 6) if n_base >= 20 else (n_base - 2, n_base + 2)
    out_ = [dict(name="baseline", group="baseline", value="paper-faithful", cm=[], vb=[])]
    if "radius" in groups:
        out_ += [dict(name=f"radius {r} mm", group="radius", value=r, cm=[f"damage.radius_mm={r}"],
                      vb=[f"damage.radius_mm={r}"]) for r in (1.5, 2.0, 3.0, 3.5)]
    if "table2" in groups:
        out_.append(dict(name="VB Table 2 (k1 0.2, k2 510)", group="table2", value="table2", cm=None, vb=TABLE2))
    if "dispersion" in groups:
        for key, b in (("b_centre", B_CENTRE), ("b_limbus", B_LIMBUS)):
            for f in (0.7, 1.3):
                out_.append(dict(name=f"{key} x{f}", group="dispersion", value=round(b * f, 4), cm=None,
                                 vb=[f"materials.dispersion.{key}={b * f:.4f}"]))
    if "targets" in groups:
        out_.append(dict(name="damage on k1, eps only", group="targets", value="fibres", cm=[], vb=[],
                         fibres_only=True))
    if "n_meridian" in groups:
        out_ += [dict(name=f"N_M {n}", group="n_meridian", value=n, cm=[f"mesh.n_meridian={n}"],
                      vb=[f"mesh.n_meridian={n}"]) for n in (n_lo, n_hi)]
    if "element" in groups:
        out_.append(dict(name="q1-sri", group="element", value="q1-sri", cm=['model.element="q1-sri"'],
                         vb=['model.element="q1-sri"']))
    if "combos" in groups:
        out_ += COMBOS
    return out_


# The combinations closest to the paper, chosen from the one-at-a-time results (docs/keratoconus.md):
# the ratio rises with a smaller damage radius (which also makes CM thin more than VB), a stiffer
# VB (Table 2's k1, k2; better aligned limbal fibres, b_limbus up) and, with q1-sri, CM thins more
# than VB everywhere (but q1-sri's thickness shows hourglass-like wiggles, docs/keratoconus.md).
_BL13 = f"materials.dispersion.b_limbus={B_LIMBUS * 1.3:.4f}"
_BC13 = f"materials.dispersion.b_centre={B_CENTRE * 1.3:.4f}"
_SRI = 'model.element="q1-sri"'
COMBOS = [
    dict(name="R 1.5 + VB Table 2", group="combos", value="combo",
         cm=["damage.radius_mm=1.5"], vb=["damage.radius_mm=1.5"] + TABLE2),
    dict(name="R 1.5 + VB b_limbus x1.3", group="combos", value="combo",
         cm=["damage.radius_mm=1.5"], vb=["damage.radius_mm=1.5", _BL13]),
    dict(name="R 1.5 + VB Table 2 + b_limbus x1.3", group="combos", value="combo",
         cm=["damage.radius_mm=1.5"], vb=["damage.radius_mm=1.5", _BL13] + TABLE2),
    dict(name="R 2.0 + VB Table 2 + b_limbus x1.3", group="combos", value="combo",
         cm=["damage.radius_mm=2.0"], vb=["damage.radius_mm=2.0", _BL13] + TABLE2),
    dict(name="R 1.5 + VB Table 2 + b x1.3 (both)", group="combos", value="combo",
         cm=["damage.radius_mm=1.5"], vb=["damage.radius_mm=1.5", _BC13, _BL13] + TABLE2),
    dict(name="q1-sri + VB Table 2 + b_limbus x1.3", group="combos", value="combo",
         cm=[_SRI], vb=[_SRI, _BL13] + TABLE2),
]


class Runner:
    """Solves (model, overrides, fibres_only) once; results cached in OUT/runs.json, final
    displacements in OUT/u/."""

    def __init__(self, outdir: Path, n_base: int, comm=MPI.COMM_WORLD):
        self.outdir, self.n_base, self.comm = Path(outdir), n_base, comm
        self.cache_path = self.outdir / "runs.json"
        cache = json.loads(self.cache_path.read_text()) if comm.rank == 0 and self.cache_path.exists() else {}
        self.cache = comm.bcast(cache, root=0)  # every rank must agree on what is solved
        self.grids = {}

    def overrides(self, overrides, levels=LEVELS, symmetry="half") -> list[str]:
        return ([f"loading.iop_mmHg={levels}", f"mesh.n_meridian={self.n_base}", f'mesh.symmetry="{symmetry}"',
                 'solver.method="newton"'] + NO_OUTPUTS + list(overrides))

    def solve(self, model: str, overrides, fibres_only=False, levels=LEVELS, symmetry="half") -> dict:
        full = self.overrides(overrides, levels, symmetry)
        key = json.dumps([SCENES[model], full, bool(fibres_only)])
        if key in self.cache:
            return self.cache[key]
        scene = load_scene(HERE / SCENES[model], full)
        t0 = time.perf_counter()
        tag = f"{len(self.cache):03d}-{model}"
        with fibres_only_damage() if fibres_only else contextlib.nullcontext():
            job = Job(scene, self.outdir / "runs" / tag, self.comm, quiet=True)
            summary = job.run()
        row = None
        if self.comm.rank == 0:
            grid, u = job.model.cmesh.grid, job.displacements[-1]
            (self.outdir / "u").mkdir(parents=True, exist_ok=True)
            np.save(self.outdir / "u" / f"{tag}.npy", u)
            last = summary["steps"][-1]
            row = {"model": model, "overrides": list(overrides), "fibres_only": bool(fibres_only), "tag": tag,
                   "levels": list(levels), "symmetry": symmetry,
                   "apex_curve_mm": [st["apex_displacement_mm"] for st in summary["steps"]],
                   "n_meridian": grid.params.n_meridian, "element": scene.model.element,
                   "iop_mmHg": last["iop_mmHg"], "apex_mm": last["apex_displacement_mm"],
                   "wall_s": time.perf_counter() - t0, **study.thinning(grid, u)}
            self.grids[tag] = grid
            out.write_json(self.cache_path, {**self.cache, key: row})
            print(f"  {model} {' '.join(overrides) or 'baseline'}{' fibres-only' if fibres_only else ''}: "
                  f"apex {row['apex_mm']:.5f} mm, thinning {row['max_thinning_um']:.2f} um "
                  f"({row['wall_s']:.0f} s)", flush=True)
        self.cache[key] = row = self.comm.bcast(row, root=0)
        return row

    def displacement(self, row):
        return np.load(self.outdir / "u" / f"{row['tag']}.npy")

    def grid_for(self, row):
        """The solved grid of a (possibly cached) run, rebuilt from its scene without solving."""
        if row["tag"] not in self.grids:
            from cornea_fenicsx.geometry.grid import build_grid
            from cornea_fenicsx.workflows.reference import scene_geometry

            scene = load_scene(HERE / SCENES[row["model"]],
                               self.overrides(row["overrides"], row.get("levels", LEVELS), row.get("symmetry", "half")))
            self.grids[row["tag"]] = build_grid(scene_geometry(scene), scene.resolved_mesh)
        return self.grids[row["tag"]]


def study_rows(runner: Runner, groups) -> list[dict]:
    rows = []
    for case in cases(runner.n_base, groups):
        fo = case.get("fibres_only", False)
        cm = runner.solve("CM", [] if case["cm"] is None else case["cm"], fo and case["cm"] is not None)
        vb = runner.solve("VB", [] if case["vb"] is None else case["vb"], fo and case["vb"] is not None)
        # the same inputs without damage (quarter): how much of CM/VB the healthy eye already has
        healthy = lambda over: [o for o in (over or []) if not o.startswith("damage.")]  # noqa: E731
        cm_h = runner.solve("CM healthy", healthy(case["cm"]), symmetry="quarter")
        vb_h = runner.solve("VB healthy", healthy(case["vb"]), symmetry="quarter")
        rows.append({"case": case["name"], "group": case["group"], "value": case["value"],
                     "cm_apex_mm": cm["apex_mm"], "vb_apex_mm": vb["apex_mm"],
                     "cm_over_vb": cm["apex_mm"] / vb["apex_mm"],
                     "cm_thinning_um": cm["max_thinning_um"], "vb_thinning_um": vb["max_thinning_um"],
                     "cm_minus_vb_thinning_um": cm["max_thinning_um"] - vb["max_thinning_um"],
                     "cm_thinning_y_mm": cm["max_thinning_y_mm"], "vb_thinning_y_mm": vb["max_thinning_y_mm"],
                     "healthy_cm_over_vb": cm_h["apex_mm"] / vb_h["apex_mm"],
                     "damage_excess": (cm["apex_mm"] / vb["apex_mm"]) / (cm_h["apex_mm"] / vb_h["apex_mm"]),
                     "_cm": cm, "_vb": vb})
    return rows


def locking_rows(runner: Runner) -> list[dict]:
    """VB keratoconus (half) and healthy (quarter) at 15 mmHg against N_M, per element."""
    ns = (20, 26, 32, 38) if runner.n_base >= 20 else (8, 10, 12, 14)
    rows = []
    for case, sym in (("VB", "half"), ("VB healthy", "quarter")):
        for element in ("q1", "q1-sri", "q2"):
            for n in ns if element != "q2" else ns[1:2]:
                over = [f"mesh.n_meridian={n}"] + ([f'model.element="{element}"'] if element != "q1" else [])
                r = runner.solve(case, over, symmetry=sym)
                rows.append({"case": case, "element": element, "n_meridian": n, "vb_apex_mm": r["apex_mm"],
                             "vb_thinning_um": r["max_thinning_um"] if case == "VB" else float("nan"),
                             "wall_s": r["wall_s"]})
    for r in rows:  # the change from N_M = 26 (the scenes' mesh) to each
        ref = next((q for q in rows if q["case"] == r["case"] and q["element"] == r["element"]
                    and q["n_meridian"] == ns[1]), None)
        r["change_from_base_pct"] = 100 * (r["vb_apex_mm"] / ref["vb_apex_mm"] - 1) if ref else float("nan")
    return rows


def healthy_rows(runner: Runner) -> list[dict]:
    """The healthy curves at the refit's levels (quarter): rms distance of each VB from CM, µm,
    as docs/calibration.md's fit measured it (unweighted, over the 10 levels)."""
    cm = runner.solve("CM healthy", [], levels=HEALTHY_LEVELS, symmetry="quarter")
    rows = []
    for case in ("VB healthy", "VB healthy Table 2"):
        vb = runner.solve(case, [], levels=HEALTHY_LEVELS, symmetry="quarter")
        diff = np.array(vb["apex_curve_mm"]) - np.array(cm["apex_curve_mm"])
        rows.append({"case": case, "scene": SCENES[case], "rms_from_cm_um": float(1000 * np.sqrt(np.mean(diff**2))),
                     "max_from_cm_um": float(1000 * np.abs(diff).max()), "vb_apex_15_mm": vb["apex_mm"],
                     "cm_apex_15_mm": cm["apex_mm"]})
    return rows


def write_csv(path: Path, rows: list[dict]) -> None:
    keys = [k for k in rows[0] if not k.startswith("_")]
    fmt = lambda v: f"{v:.6g}" if isinstance(v, float) else str(v)  # noqa: E731
    out.atomic_write_text(path, "\n".join([",".join(keys)] + [",".join(fmt(r[k]) for k in keys) for r in rows]) + "\n")


def plot_bars(path: Path, rows: list[dict]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cornea_fenicsx.results.plots import save_figure

    base = rows[0]
    names = [r["case"] for r in rows]
    y = np.arange(len(rows))[::-1]
    colours = [f"C{list(dict.fromkeys(r['group'] for r in rows)).index(r['group'])}" for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 0.32 * len(rows) + 1.6), sharey=True)
    ax = axes[0]
    ax.barh(y, [r["cm_over_vb"] - 1 for r in rows], left=1, color=colours)
    ax.axvline(base["cm_over_vb"], color="0.3", lw=0.8, ls=":")
    ax.axvline(PAPER_RATIO, color="k", lw=1.2, ls="--", label="paper ≈ 1.07")
    ax.plot([r["healthy_cm_over_vb"] for r in rows], y, "k|", ms=12, mew=2, label="same inputs, healthy")
    ax.set_xlabel("CM/VB apex displacement, 15 mmHg")
    ratios = [r[k] for r in rows for k in ("cm_over_vb", "healthy_cm_over_vb")]
    ax.set_xlim(min(0.98, min(ratios) - 0.005), max(1.09, max(ratios) + 0.005))
    ax.legend(loc="lower right", fontsize=8)
    ax.set_yticks(y, names, fontsize=8)
    ax = axes[1]
    ax.barh(y + 0.2, [r["cm_thinning_um"] for r in rows], height=0.4, color="C0", label="CM")
    ax.barh(y - 0.2, [r["vb_thinning_um"] for r in rows], height=0.4, color="C1", label="VB")
    ax.set_xlabel("largest local thinning on SI (µm)")
    ax.legend(loc="lower right", fontsize=8)
    ax = axes[2]
    ax.barh(y, [r["cm_minus_vb_thinning_um"] for r in rows], color=colours)
    ax.axvline(0, color="k", lw=1.0)
    ax.axvline(base["cm_minus_vb_thinning_um"], color="0.3", lw=0.8, ls=":")
    ax.set_xlabel("CM − VB thinning (µm; paper: > 0)")
    for ax in axes:
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle("Keratoconus at 15 mmHg, one input at a time (dotted: baseline), half model")
    save_figure(fig, path)
    plt.close(fig)


def closest(rows: list[dict]) -> dict:
    """The case nearest CM/VB = 1.07 among those with CM thinning > VB's (else nearest overall)."""
    ok = [r for r in rows if r["cm_minus_vb_thinning_um"] > 0] or rows
    return min(ok, key=lambda r: abs(r["cm_over_vb"] - PAPER_RATIO))


def plot_closest(runner: Runner, row: dict, outdir: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cornea_fenicsx.results.plots import save_figure

    runs = {}
    for model in ("cm", "vb"):
        r = row[f"_{model}"]
        runs[f"{model.upper()} keratoconus"] = {"grid": runner.grid_for(r), "u": runner.displacement(r)}
    study.plot_profiles(outdir / "fig9_closest.png", list(runs.items()), f"{row['case']}: CM vs VB, 15 mmHg")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label, run in runs.items():
        xt, _, t, _ = study.si_columns(run["grid"], run["u"])
        ax.plot(xt[:, 1], 1000 * t, label=label)
    _, _, t_ref, _ = study.si_columns(run["grid"], np.zeros_like(run["u"]))
    ax.plot(xt[:, 1], 1000 * t_ref, color="0.5", lw=0.8, ls=":", label="unloaded")
    ax.set_xlabel("y, superior-inferior (mm)")
    ax.set_ylabel("thickness (µm)")
    ax.set_title(row["case"], fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, outdir / "thickness_closest.png")
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None,
                        help="default benchmarks/out/keratoconus_sensitivity[-quick]")
    parser.add_argument("--quick", action="store_true", help="coarse mesh, N_M = 10")
    parser.add_argument("--only", nargs="+", choices=GROUPS, default=None, help="groups to run (default all)")
    parser.add_argument("--figures", type=Path, default=None, help="copy CSVs and PNGs here (docs/figures)")
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    n_base = 10 if args.quick else 26
    outdir = args.out or Path("benchmarks/out") / ("keratoconus_sensitivity" + ("-quick" if args.quick else ""))
    groups = args.only or GROUPS
    t0 = time.perf_counter()
    runner = Runner(outdir, n_base, comm)
    rows = study_rows(runner, groups)
    lock = locking_rows(runner) if "locking" in groups else None
    healthy = healthy_rows(runner) if "healthy" in groups else None
    if comm.rank != 0:
        return rows, lock, healthy
    written = [outdir / "keratoconus_sensitivity.csv", outdir / "keratoconus_sensitivity.png"]
    write_csv(written[0], rows)
    plot_bars(written[1], rows)
    best = closest(rows)
    plot_closest(runner, best, outdir)
    written += [outdir / "fig9_closest.png", outdir / "thickness_closest.png"]
    if lock:
        written.append(outdir / "keratoconus_vb_locking.csv")
        write_csv(written[-1], lock)
    if healthy:
        written.append(outdir / "keratoconus_vb_healthy_rms.csv")
        write_csv(written[-1], healthy)
    print("case,CM apex,VB apex,CM/VB,CM thinning,VB thinning,healthy CM/VB,excess")
    for r in rows:
        print(f"{r['case']},{r['cm_apex_mm']:.5f},{r['vb_apex_mm']:.5f},{r['cm_over_vb']:.4f},"
              f"{r['cm_thinning_um']:.2f},{r['vb_thinning_um']:.2f},{r['healthy_cm_over_vb']:.4f},"
              f"{r['damage_excess']:.4f}")
    print(f"closest to the paper: {best['case']}: CM/VB {best['cm_over_vb']:.4f}, thinning CM "
          f"{best['cm_thinning_um']:.2f} vs VB {best['vb_thinning_um']:.2f} um")
    if lock:
        for r in lock:
            print(f"{r['case']} {r['element']} N_M {r['n_meridian']}: {r['vb_apex_mm']:.5f} mm "
                  f"({r['change_from_base_pct']:+.2f} %)")
    for r in healthy or ():
        print(f"{r['case']}: rms from CM healthy {r['rms_from_cm_um']:.2f} um (max {r['max_from_cm_um']:.2f})")
    if args.figures:
        args.figures.mkdir(parents=True, exist_ok=True)
        for path in written:
            name = path.name if path.name.startswith("keratoconus_") else "keratoconus_" + path.name
            shutil.copyfile(path, args.figures / name)
    print(f"total {time.perf_counter() - t0:.0f} s")
    return rows, lock, healthy


if __name__ == "__main__":
    main()
