"""The report of `cornea treat` (rank 0): DIR/summary.json with pre and post side by side and
the `treatment` block, and the figures DIR/treat_*.png (docs/treatments.md)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from ..results import files as out
from .factories import versions
from .reference import scene_geometry

TREAT_SCHEMA = "cornea-fenicsx/treat/1"
FIGURES = {"profiles": "treat_si_profile.png", "power": "treat_power_tangential_difference.png",
           "pachymetry": "treat_pachymetry_difference.png"}


def shown(scene, grid, positions):
    """(whole grid, positions on it): a reduced model's grid and node positions reflected onto
    the whole cornea (results.mirror); the grid itself when it is whole."""
    from ..results.mirror import mirror_vectors, whole_grid

    if grid.params.symmetry == "full":
        return grid, positions
    return whole_grid(scene_geometry(scene), grid), mirror_vectors(grid, positions)


def apex_nodes(grid):
    """(anterior, posterior) index of the apex column, or None if the part has none."""
    n, nl = grid.params.n_meridian, grid.params.n_layers
    ijs = grid.node_ijs
    centre = (2 * ijs[:, 0] == n) & (2 * ijs[:, 1] == n)
    top, bottom = np.nonzero(centre & (ijs[:, 2] == nl))[0], np.nonzero(centre & (ijs[:, 2] == 0))[0]
    return (int(top[0]), int(bottom[0])) if len(top) and len(bottom) else None


def write_summary(outdir: Path, summary: dict) -> None:
    out.write_json(Path(outdir) / "summary.json", summary)


def base_summary(t) -> dict:
    return {"schema": TREAT_SCHEMA, "status": "completed", "scene": t.scene.to_dict(),
            "versions": versions(), "mpi_ranks": t.comm.size, "stress_free": t.stress_free,
            "wall_s": time.perf_counter() - t.t0}


def _final_state(t, job):
    """(whole grid, final positions, reference positions, clinical state) of a job's last level."""
    from ..analysis.clinical import anterior_state

    grid = job.model.cmesh.grid
    whole, final = shown(t.pre_scene, grid, grid.nodes + job.displacements[-1])
    return whole, final, whole.nodes, anterior_state(whole, final - whole.nodes, "full")


def _side(job, state) -> dict:
    summary = job.summary
    whole, final, _, _ = state
    last = summary["steps"][-1]
    apex = apex_nodes(whole)
    side = {"directory": job.outdir.name, "status": summary["status"], "iop_mmHg": last["iop_mmHg"],
            "apex_displacement_mm": last["apex_displacement_mm"],
            "central_thickness_mm": last["central_thickness_mm"],
            "apex_z_mm": None if apex is None else float(final[apex[0], 2]),
            "reference_apex_z_mm": None if apex is None else float(whole.nodes[apex[0], 2])}
    clinical = summary.get("clinical", {})
    if "final" in clinical:
        side["clinical"] = clinical["final"]
    return side


def treatment_block(t, pre_state, post_state) -> dict:
    from ..analysis import treatment as tr

    pre, post = t.pre.summary, t.post.summary
    block = {"kinds": [k for k, on in (("crosslinking", t.scene.crosslinking.active),
                                        ("prk", t.scene.surgery.active)) if on]}
    if t.scene.crosslinking.active:
        block["crosslinking"] = dataclasses.asdict(t.scene.crosslinking)
    if t.surgery is not None:
        block["surgery"] = t.surgery
    block["iop_mmHg"] = post["steps"][-1]["iop_mmHg"]
    pc, qc = pre.get("clinical", {}), post.get("clinical", {})
    if "final" in pc and "final" in qc:
        block.update(tr.comparison(pc["final"], qc["final"]))
    steps = pre["steps"][-1], post["steps"][-1]
    block["apex_displacement_mm"] = tr._delta(steps[0]["apex_displacement_mm"], steps[1]["apex_displacement_mm"])
    za, zb = _side(t.pre, pre_state)["apex_z_mm"], _side(t.post, post_state)["apex_z_mm"]
    block["apex_z_mm"] = tr._delta(za, zb)
    if t.scene.damage.active and "cone" in pc:
        block["cone"] = tr.cone_change(pre_state[3][0].surface, post_state[3][0].surface, pc["cone"])
    if t.surgery is not None:
        whole_rigid = shown(t.pre_scene, t.pre.model.cmesh.grid, t.rigid)
        powers = [tr.central_power(g, x).mean_D for g, x in
                  ((pre_state[0], pre_state[1]), (post_state[0], post_state[1]), whole_rigid)]
        block["prk"] = tr.prk_outcome(t.scene.surgery.correction_D, *powers)
    block["definitions"] = {
        "delta": "post - pre, both loaded to the same IOP; apex_displacement_mm each from its own "
                 "stress-free reference (an ablated reference is thinner), apex_z_mm the loaded apex",
        "sim_k, kmax, thinnest": "the clinical report's (docs/outputs.md), of the loaded eyes"}
    return block


def write_figures(t, pre_state, post_state) -> dict:
    from ..analysis.clinical import ZONE_MM
    from ..analysis.optics import power_map
    from ..results.plots import plot_difference_map, plot_treatment_profiles

    outdir, iop = t.outdir, t.post.summary["steps"][-1]["iop_mmHg"]
    (gp, xp, _, (op, tp)), (gq, xq, _, (oq, tq)) = pre_state, post_state
    plot_treatment_profiles(outdir / FIGURES["profiles"], [
        ("pre, stress-free", gp, None, "--", "0.55"), (f"pre, {iop:g} mmHg", gp, xp - gp.nodes, "-", "k"),
        ("post, stress-free", gq, None, ":", "tab:red"), (f"post, {iop:g} mmHg", gq, xq - gq.nodes, "-", "tab:red")],
        iop)
    before = power_map(op.surface, "tangential", ZONE_MM, 161)
    after = power_map(oq.surface, "tangential", ZONE_MM, 161, centre=(before.centre_x_mm, before.centre_y_mm))
    plot_difference_map(outdir / FIGURES["power"], before.x_mm, before.y_mm, after.power_D - before.power_D,
                        f"tangential power, post - pre ({iop:g} mmHg)", "change of tangential power (D)",
                        marker=(oq.kmax.x_mm, oq.kmax.y_mm))
    plot_difference_map(outdir / FIGURES["pachymetry"], tp.x_mm, tp.y_mm,
                        1e3 * (tq.thickness_mm - tp.thickness_mm),
                        f"thickness, post - pre ({iop:g} mmHg)", "change of thickness (µm)")
    return dict(FIGURES)


def write_report(t) -> dict:
    """DIR/summary.json (and the figures when output.plots): returns the summary."""
    pre_state, post_state = _final_state(t, t.pre), _final_state(t, t.post)
    summary = base_summary(t)
    summary.update({"pre": _side(t.pre, pre_state), "post": _side(t.post, post_state),
                    "treatment": treatment_block(t, pre_state, post_state)})
    if t.scene.output.plots:
        summary["figures"] = write_figures(t, pre_state, post_state)
    if t.surgery is not None:
        summary["files"] = {"ablated_nodes": "ablated_nodes.npz"}
    summary["wall_s"] = base_summary(t)["wall_s"]
    write_summary(t.outdir, summary)
    return summary

