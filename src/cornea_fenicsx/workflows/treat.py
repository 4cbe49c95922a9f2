"""`cornea treat`: what happens to this eye at its IOP after a treatment (docs/treatments.md).

1. The scene's geometry is the measured (loaded) one at its last IOP level; it is unloaded with
   the pre-treatment properties (`workflows.unload`, as `cornea unload`; DIR/unload/), unless
   the reference is already stress-free (`--no-unload`, e.g. `cornea unload`'s
   unloaded-scene.toml).
2. Pre-operative run: the untreated scene on the stress-free reference, loaded to the IOP
   (a `Job`, DIR/pre/; it reproduces the measured shape to the unload tolerance).
3. The treatment is applied to the stress-free configuration: cross-linking as a stiffening
   field (the scene's `[crosslinking]`); PRK as a new reference (DIR/ablated_nodes.npz): the
   laser removes, from the loaded eye, the Munnerlyn profile designed on its measured central
   power; the cut is carried to the stress-free reference along the node columns
   (`geometry.ablation`).
4. Post-operative run: the treated scene on that reference, reloaded to the same IOP (DIR/post/).
5. DIR/summary.json: pre and post side by side and the `treatment` block; DIR/treat_*.png.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, SolverFailure
from ..results import files as out
from .reference import scene_geometry
from .treat_report import FIGURES, TREAT_SCHEMA, apex_nodes, shown, write_report  # noqa: F401
from .treatment import treated, untreated

ABLATED_NODES = "ablated_nodes.npz"


@dataclass(frozen=True)
class TreatSettings:
    """unload: find the stress-free reference first (else the scene's is taken as stress-free);
    tolerance_mm, max_iterations: of the unload's fixed point; quiet: no progress output."""

    unload: bool = True
    tolerance_mm: float = 1e-3
    max_iterations: int = 30
    quiet: bool = True


def check_treatable(scene) -> None:
    if not treated(scene):
        raise InputError("crosslinking.enabled", "cornea treat needs a treatment: [crosslinking] "
                         "enabled = true and/or [surgery] kind = 'prk'")
    if scene.solver.method == "arc-length":
        raise InputError("solver.method", "cornea treat steps the IOP levels: use 'newton' or "
                         "'dynamic-relaxation'")


class Treatment:
    """One treatment workflow into DIR (see the module docstring); `run()` returns the summary
    on rank 0 (None elsewhere)."""

    def __init__(self, scene, outdir: Path, comm, settings: TreatSettings = TreatSettings()):
        check_treatable(scene)
        self.scene, self.outdir, self.comm, self.settings = scene, Path(outdir), comm, settings
        pre = untreated(scene)
        self.pre_scene = pre if pre.output.clinical else pre.with_values({"output.clinical": True})
        self.t0 = time.perf_counter()
        self.stress_free = {"performed": False}
        self.surgery = None  # the PRK design, when there is one
        self.rigid = None    # the ablated loaded pre-operative nodes (no mechanics)

    def say(self, text: str) -> None:
        if self.comm.rank == 0 and not self.settings.quiet:
            print(f"treat: {text}", flush=True)

    def run(self) -> dict | None:
        reference = self._stress_free()
        self.say("pre-operative eye, reloaded")
        self.pre = self._job(reference, "pre")
        post_scene = self._treat(reference)
        self.say("treated eye, reloaded to the same IOP")
        self.post = self._job(post_scene, "post")
        if self.comm.rank != 0:
            return None
        return write_report(self)

    # -- the steps -------------------------------------------------------------------------
    def _stress_free(self):
        """The untreated scene on the stress-free reference (unloaded, or the scene's own)."""
        if not self.settings.unload:
            return self.pre_scene
        from ..fem.mesh import create
        from .unload import NODES_FILE, unload
        from .unload_outputs import unloaded_scene, write_outputs

        scene, comm = self.pre_scene, self.comm
        self.say("unloading the measured geometry with the pre-treatment properties")
        cmesh = create(scene_geometry(scene), scene.resolved_mesh, comm)
        result = unload(scene, comm, tolerance_mm=self.settings.tolerance_mm,
                        max_iterations=self.settings.max_iterations, cmesh=cmesh)
        udir = self.outdir / "unload"
        if comm.rank == 0:
            write_outputs(udir, scene, result, cmesh.grid)
        comm.barrier()
        if not result.converged:
            raise SolverFailure(f"treat: the unload did not converge in {result.iterations} iterations "
                                f"(max surface mismatch {result.mismatch_mm[-1] * 1e3:.4g} um); see {udir}")
        info = result.as_dict()
        self.stress_free = {"performed": True, "directory": "unload", "iterations": info["iterations"],
                            "forward_solves": info["forward_solves"],
                            "final_max_surface_mismatch_mm": info["final_max_surface_mismatch_mm"],
                            "max_node_shift_mm": info["max_node_shift_mm"], "tolerance_mm": info["tolerance_mm"]}
        return unloaded_scene(scene, udir / NODES_FILE)

    def _job(self, scene, name: str):
        from .run import Job

        job = Job(scene, self.outdir / name, self.comm, quiet=self.settings.quiet)
        job.summary = job.run()
        return job

    def _treat(self, reference):
        """The treated scene on the stress-free reference: its cross-linking, and for PRK the
        ablated reference nodes."""
        post = dataclasses.replace(reference, crosslinking=self.scene.crosslinking)
        if not self.scene.surgery.active:
            return post
        from .unload_outputs import unloaded_scene

        self.say("ablating (PRK) the stress-free reference")
        grid = self.pre.model.cmesh.grid
        nodes = self._ablated(grid)
        path = self.outdir / ABLATED_NODES
        if self.comm.rank == 0:
            out.write_reference_nodes(path, nodes, grid.params, preoperative_nodes=grid.nodes)
        self.comm.barrier()
        return unloaded_scene(post, path)

    def _ablated(self, grid) -> np.ndarray:
        """The ablated stress-free reference (rank 0 designs and cuts, every rank gets it)."""
        comm = self.comm
        nodes = error = None
        if comm.rank == 0:
            try:
                nodes = self._design_and_cut(grid, self.pre.displacements[-1])
            except InputError as err:
                error = (err.field, err.allowed)
        error = comm.bcast(error, root=0)
        if error is not None:
            raise InputError(*error)
        return comm.bcast(nodes, root=0)

    def _design_and_cut(self, grid, displacement) -> np.ndarray:
        from ..analysis.treatment import design_radius_mm, fit_anterior
        from ..geometry.ablation import ablate, munnerlyn_approx_um

        surgery = self.scene.surgery
        loaded = grid.nodes + displacement
        whole, whole_loaded = shown(self.pre_scene, grid, loaded)
        radius = design_radius_mm(whole, whole_loaded)
        profile = surgery.profile(radius)
        surface = fit_anterior(grid, loaded)
        nodes = ablate(grid, grid.nodes, loaded, profile.depth, surface.z)
        self.rigid = ablate(grid, loaded, loaded, profile.depth, surface.z)
        apex = apex_nodes(grid)
        self.surgery = {**dataclasses.asdict(surgery), "design_radius_mm": radius,
                        "post_radius_mm": profile.post_radius_mm, "index": profile.index,
                        "centre_depth_um": 1e3 * profile.centre_depth_mm,
                        "max_depth_um": 1e3 * profile.max_depth_mm,
                        "munnerlyn_approx_um": munnerlyn_approx_um(surgery.correction_D, surgery.optical_zone_mm),
                        "apex_removed_um": None if apex is None else
                        float(1e3 * np.linalg.norm(self.rigid[apex[0]] - loaded[apex[0]]))}
        return nodes


def treat(scene, outdir: Path, comm, settings: TreatSettings = TreatSettings()) -> dict | None:
    """Run the treatment workflow of a scene into outdir (the summary on rank 0)."""
    return Treatment(scene, outdir, comm, settings).run()
