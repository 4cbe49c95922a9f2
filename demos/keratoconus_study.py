"""Keratoconus with the coupled (CM) and variance-based (VB) models: paper Fig. 6-9.

Runs demos/{healthy-inflation, keratoconus, healthy-vb, keratoconus-vb}.toml to 15 mmHg
(each on the smallest symmetric part it allows) and writes into results/keratoconus-study/:
  fig6_iop_apex.png         IOP against apex displacement, CM and VB, healthy and keratoconus
  fig7_cm_profiles.png      SI meridian section, healthy vs keratoconus (CM), colour = u_z
  fig8_vb_profiles.png      the same for VB
  fig9_cm_vs_vb.png         keratoconus, CM against VB
  thickness_si.png          thickness along the SI meridian (thinning at the cone)
  study.csv / study.json    apex displacements, CM/VB ratio, thinnest point per model

Usage: python demos/keratoconus_study.py [--out DIR] [--quick]   (--quick: N_M = 14)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import cornea_fenicsx  # noqa: F401
from mpi4py import MPI

from cornea_fenicsx.results import files as out
from cornea_fenicsx.results.plots import save_figure
from cornea_fenicsx.workflows.run import Job
from cornea_fenicsx.workflows.scene_io import load_scene

HERE = Path(__file__).resolve().parent
CASES = {"CM healthy": "healthy-inflation.toml", "CM keratoconus": "keratoconus.toml",
         "VB healthy": "healthy-vb.toml", "VB keratoconus": "keratoconus-vb.toml"}
LEVELS = "loading.iop_mmHg=[1.5, 3.0, 4.5, 6.0, 7.5, 9.0, 10.5, 12.0, 13.5, 15.0]"


def run_cases(outdir: Path, quick: bool) -> dict:
    runs = {}
    for label, file in CASES.items():
        overrides = [LEVELS, "mesh.symmetry=\"auto\"", "output.fields=false"]
        if quick:
            overrides.append("mesh.n_meridian=14")
        scene = load_scene(HERE / file, overrides)
        job = Job(scene, outdir / label.replace(" ", "-"), MPI.COMM_WORLD, quiet=True)
        summary = job.run()
        runs[label] = {"steps": summary["steps"] if summary else None, "grid": job.model.cmesh.grid,
                       "u": job.displacements[-1] if job.displacements else None}
    return runs


def si_columns(grid, u):
    """y, anterior (y, z) and posterior (y, z) lines and thickness of the x = 0 columns."""
    n, nl = grid.params.n_meridian, grid.params.n_layers
    ijs = grid.node_ijs
    x = grid.nodes + u
    col = 2 * ijs[:, 0] == n
    top = col & (ijs[:, 2] == nl)
    bot = col & (ijs[:, 2] == 0)
    order_t = np.argsort(ijs[top, 1])
    order_b = np.argsort(ijs[bot, 1])
    xt, xb = x[top][order_t], x[bot][order_b]
    return xt, xb, np.linalg.norm(xt - xb, axis=1), u[top][order_t]


def thinning(grid, u):
    """The thinnest point of the SI meridian and its largest local thinning: reference minus
    deformed thickness of the x = 0 node columns, maximised along y (the "local thinning" the
    models are compared by), in µm, with the deformed y (mm) of each."""
    xt, _, t, _ = si_columns(grid, u)
    _, _, t_ref, _ = si_columns(grid, np.zeros_like(u))
    k = int(np.argmin(t - t_ref))
    return {"thinnest_si_um": float(1000 * t.min()), "thinnest_si_y_mm": float(xt[np.argmin(t), 1]),
            "max_thinning_um": float(1000 * (t_ref - t).max()), "max_thinning_y_mm": float(xt[k, 1])}


def plot_profiles(path, pairs, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.4))
    vmax = max(np.abs(r["u"][:, 2]).max() for _, r in pairs)
    for (label, run), style in zip(pairs, ("-", "--")):
        xt, xb, _, ut = si_columns(run["grid"], run["u"])
        for line in (xt, xb):
            ax.plot(line[:, 1], line[:, 2], style, color="0.3", lw=0.8, label=label if line is xt else None)
        sc = ax.scatter(xt[:, 1], xt[:, 2], c=ut[:, 2], s=12, cmap="viridis", vmin=0, vmax=vmax)
    fig.colorbar(sc, ax=ax, label="axial displacement u_z (mm)")
    ax.set_xlabel("y, superior-inferior (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_aspect("equal")
    ax.legend(loc="lower center")
    ax.set_title(title)
    save_figure(fig, path)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/keratoconus-study"))
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    runs = run_cases(args.out, args.quick)
    if MPI.COMM_WORLD.rank != 0:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for label, run in runs.items():
        ax.plot([0] + [s["apex_displacement_mm"] for s in run["steps"]],
                [0] + [s["iop_mmHg"] for s in run["steps"]], "-" if "CM" in label else "--", label=label)
    ax.set_xlabel("apex displacement (mm)")
    ax.set_ylabel("IOP (mmHg)")
    ax.legend()
    ax.grid(alpha=0.3)
    save_figure(fig, args.out / "fig6_iop_apex.png")
    plt.close(fig)
    plot_profiles(args.out / "fig7_cm_profiles.png", [(k, runs[k]) for k in ("CM healthy", "CM keratoconus")], "CM: healthy vs keratoconus, 15 mmHg")
    plot_profiles(args.out / "fig8_vb_profiles.png", [(k, runs[k]) for k in ("VB healthy", "VB keratoconus")], "VB: healthy vs keratoconus, 15 mmHg")
    plot_profiles(args.out / "fig9_cm_vs_vb.png", [(k, runs[k]) for k in ("CM keratoconus", "VB keratoconus")], "Keratoconus: CM vs VB, 15 mmHg")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    grid0 = runs["CM healthy"]["grid"]
    rows = {}
    for label, run in runs.items():
        xt, _, t, _ = si_columns(run["grid"], run["u"])
        ax.plot(xt[:, 1], 1000 * t, label=label)
        rows[label] = {"apex_mm_15": run["steps"][-1]["apex_displacement_mm"], **thinning(run["grid"], run["u"])}
    _, _, t_ref, _ = si_columns(grid0, np.zeros((len(grid0.nodes), 3)))
    ax.set_xlabel("y, superior-inferior (mm)")
    ax.set_ylabel("thickness (µm)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, args.out / "thickness_si.png")
    plt.close(fig)
    ratio = rows["CM keratoconus"]["apex_mm_15"] / rows["VB keratoconus"]["apex_mm_15"]
    result = {"cases": rows, "cm_over_vb_keratoconus_15mmHg": ratio,
              "cm_over_vb_healthy_15mmHg": rows["CM healthy"]["apex_mm_15"] / rows["VB healthy"]["apex_mm_15"]}
    out.write_json(args.out / "study.json", result)
    lines = ["case,apex_mm_15,thinnest_si_um,thinnest_si_y_mm,max_thinning_um,max_thinning_y_mm"]
    lines += [f"{k},{v['apex_mm_15']:.6f},{v['thinnest_si_um']:.2f},{v['thinnest_si_y_mm']:.3f},"
              f"{v['max_thinning_um']:.2f},{v['max_thinning_y_mm']:.3f}" for k, v in rows.items()]
    out.atomic_write_text(args.out / "study.csv", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"CM/VB apex displacement, keratoconus, 15 mmHg: {ratio:.3f} (paper: about 1.07)")


if __name__ == "__main__":
    main()
