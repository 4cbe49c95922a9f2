"""The files of `cornea unload` (DIR): unloaded_nodes.npz, unloaded.msh, unloaded-scene.toml
(the scene on the unloaded reference) and unload.json."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..results import files as out
from ..results.files import write_reference_nodes
from .factories import versions
from .scene_io import scene_to_toml
from .unload import JSON_FILE, MSH_FILE, NODES_FILE, SCENE_FILE, UNLOAD_SCHEMA, UnloadResult


def unloaded_scene(scene, nodes_path: Path):
    """The scene on the unloaded reference: mesh.reference_nodes set (symmetry and, for
    resolution 'auto', the mesh size made explicit: the nodes file fixes them)."""
    mesh = scene.resolved_mesh
    return scene.with_values({"mesh.symmetry": mesh.symmetry, "mesh.resolution": "manual",
                              "mesh.n_meridian": mesh.n_meridian, "mesh.n_layers": mesh.n_layers,
                              "mesh.reference_nodes": str(Path(nodes_path).absolute())})


def write_outputs(outdir: Path, scene, result: UnloadResult, grid) -> dict:
    """unloaded_nodes.npz, unloaded.msh, unloaded-scene.toml and unload.json in outdir (rank 0).
    The scene file names the nodes file relatively, so DIR can be moved as a whole."""
    from ..fem.mesh import write_msh

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    params = scene.resolved_mesh
    nodes_path = outdir / NODES_FILE
    write_reference_nodes(nodes_path, result.reference_nodes, params,
                          measured_nodes=result.measured_nodes, iop_mmHg=result.iop_mmHg)
    write_msh(dataclasses.replace(grid, nodes=result.reference_nodes), outdir / MSH_FILE)
    target = unloaded_scene(scene, nodes_path)
    text = scene_to_toml(target)
    absolute = f'reference_nodes = "{target.mesh.reference_nodes}"'.replace("\\", "\\\\")
    assert text.count(absolute) == 1
    text = text.replace(absolute, f'reference_nodes = "{NODES_FILE}"')
    out.atomic_write_text(outdir / SCENE_FILE, text)
    report = _geometry_report(grid, result)
    summary = {"schema": UNLOAD_SCHEMA, **result.as_dict(), "unloaded": report,
               "files": {"nodes": NODES_FILE, "msh": MSH_FILE, "scene": SCENE_FILE},
               "scene": scene.to_dict(), "versions": versions()}
    out.write_json(outdir / JSON_FILE, summary)
    return summary


def _geometry_report(grid, result: UnloadResult) -> dict:
    n, nl = grid.params.n_meridian, grid.params.n_layers
    ijs = grid.node_ijs
    centre = (2 * ijs[:, 0] == n) & (2 * ijs[:, 1] == n)
    top = np.nonzero(centre & (ijs[:, 2] == nl))[0]
    bottom = np.nonzero(centre & (ijs[:, 2] == 0))[0]
    X, x = result.reference_nodes, result.measured_nodes
    report = {"max_node_shift_mm": float(np.max(np.linalg.norm(X - x, axis=1), initial=0.0))}
    if len(top) and len(bottom):
        a, b = top[0], bottom[0]
        report.update({
            "apex_shift_mm": float(X[a, 2] - x[a, 2]),
            "central_thickness_mm": float(np.linalg.norm(X[a] - X[b])),
            "measured_central_thickness_mm": float(np.linalg.norm(x[a] - x[b]))})
    return report
