"""Paper Fig. 4B: one odd unit cell (ECM + its 16 trusses, Table 2) in planar equibiaxial
tension, f = L_IP / L_OP = 0.5, 1, 2 at equal lateral facet area L_IP L_OP = 1 mm^2.

Left: lateral facet force against the in-plane stretch (thickness held, lambda_z = 1: the
paper's reading, solid; thickness free, sigma_zz = 0: dashed). Right: force(f) - force(1),
the shape-factor effect (through the body-diagonal crosslinks alone). See cornea_fenicsx.microstructure.unit_cell and docs/accuracy.md.
Writes docs/figures/unit_cell_fig4b.png and unit_cell_fig4b.csv (or --out). Takes a second.

    .venv/bin/python demos/unit_cell_study.py [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from cornea_fenicsx.microstructure.unit_cell import equibiaxial_response

ROOT = Path(__file__).resolve().parents[1]
SHAPES = (0.5, 1.0, 2.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    stretch = np.linspace(1.0, 1.03, 61)
    res = {(th, f): equibiaxial_response(f, stretch, thickness=th) for th in ("fixed", "free") for f in SHAPES}

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    colours = dict(zip(SHAPES, ("tab:blue", "tab:orange", "tab:green")))
    for (th, f), r in res.items():
        style = "-" if th == "fixed" else "--"
        lab = f"f={f:g}, thickness {th}"
        a.plot(stretch, r.force_N, style, color=colours[f], label=lab)
        b.plot(stretch, r.force_N - res[(th, 1.0)].force_N, style, color=colours[f], label=lab)
    a.set_yscale("log")
    a.set_ylim(1e-3, None)
    a.set_xlabel("in-plane stretch")
    a.set_ylabel("lateral facet force (N), facet area 1 mm²")
    a.set_title("unit cell, planar equibiaxial tension")
    b.set_xlabel("in-plane stretch")
    b.set_ylabel("force(f) - force(f = 1)  (N)")
    b.set_title("the shape-factor effect (body diagonals)")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "unit_cell_fig4b.png", dpi=150)
    plt.close(fig)

    with open(args.out / "unit_cell_fig4b.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["thickness", "f", "stretch", "force_N", "ecm_N", "collagen_N", "crosslink_in_plane_N",
                    "body_diagonal_N", "body_diagonal_stretch", "thickness_stretch"])
        for (th, f), r in res.items():
            for k in range(len(stretch)):
                w.writerow([th, f, round(stretch[k], 6), r.force_N[k], r.ecm_N[k], r.collagen_N[k],
                            r.crosslink_N[k], r.body_diagonal_N[k], r.body_diagonal_stretch[k],
                            r.thickness_stretch[k]])
    for th in ("fixed", "free"):
        forces = ", ".join(f"f={f:g}: {res[(th, f)].force_N[40]:.5f} N" for f in SHAPES)
        print(f"thickness {th}, stretch {stretch[40]:.3f}: {forces}")
    print(f"wrote {args.out}/unit_cell_fig4b.png, unit_cell_fig4b.csv")


if __name__ == "__main__":
    main()
