"""Where the reference configuration comes from, besides Table 1's biconic.

Two scene inputs, both files, both checked when the scene is validated (exit status 2, the
dotted key named) and both keying the mesh cache by their content (sha256), not their path:

- `[topography] elevation_csv`: a patient's elevation map (CSV columns x, y, anterior_z,
  posterior_z in mm, see `geometry/topography.py`), fitted by least squares — a biconic per surface
  plus Zernike terms up to `zernike_order` — and meshed exactly as the biconic is. The
  `[geometry]` section (the clinical biconic parameters) must then stay at its defaults: the
  fitted surfaces replace it, and a biconic value given as well would be silently unused.
- `[mesh] reference_nodes`: a .npz whose array `nodes` holds every grid node's reference
  coordinates (mm) in grid order (`geometry/grid.py`; the order of `solution.npz` and `cornea export`)
  for exactly the scene's n_meridian, n_layers and symmetry. It replaces the node positions
  the geometry would give (the topology, tags and trusswork are the grid's); `cornea unload`
  writes one (the stress-free configuration, `workflows/unload.py`).

Relative paths in a scene file are relative to the scene file's directory, relative paths
given with `--set` to the current directory; the validated scene holds absolute paths, so the
`scene.toml` a run writes reproduces it from anywhere.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from ..errors import InputError
from ..geometry.biconic import CorneaGeometry
from ..geometry.elevation_map import MIRROR_TOLERANCE_MM, mirror_asymmetry_mm
from ..geometry.reference_nodes import reference_nodes

PATH_KEYS = (("mesh", "reference_nodes"), ("topography", "elevation_csv"))


def resolve_paths(table: dict, base: Path) -> dict:
    """Make the relative file paths of a scene table absolute against `base` (in place)."""
    for section, key in PATH_KEYS:
        node = table.get(section)
        if isinstance(node, dict) and isinstance(node.get(key), str) and node[key]:
            if not os.path.isabs(node[key]):
                node[key] = os.path.abspath(os.path.join(base, node[key]))
    return table


def surface_symmetry(scene) -> tuple[bool, bool]:
    """Whether the reference surfaces are mirror-symmetric about x = 0 and about y = 0: always
    for the biconic; for an elevation map, when its fit is within MIRROR_TOLERANCE_MM."""
    topo = getattr(scene, "topography", None)
    if topo is None or not topo.active:
        return True, True
    dx, dy = mirror_asymmetry_mm(topo.fit())
    return dx <= MIRROR_TOLERANCE_MM, dy <= MIRROR_TOLERANCE_MM


def scene_geometry(scene):
    """The surfaces the scene's mesh is built on: the elevation fit, else the biconic."""
    topo = getattr(scene, "topography", None)
    return topo.fit() if topo is not None and topo.active else scene.geometry


def check_scene(scene) -> None:
    """Cross-section checks (called by Scene.__post_init__)."""
    if scene.mesh.reference_nodes:
        try:
            reference_nodes(scene.mesh)
        except InputError as err:
            raise err.prefixed("mesh.") from None
    topo = getattr(scene, "topography", None)
    if topo is None or not topo.active:
        return
    default = CorneaGeometry()
    for f in dataclasses.fields(CorneaGeometry):
        if getattr(scene.geometry, f.name) != getattr(default, f.name):
            raise InputError(f"geometry.{f.name}", "must be left at its default when "
                             "topography.elevation_csv is set (the fitted surfaces replace the "
                             "biconic; set the limbus diameter with topography.diameter_mm)")
    sym = scene.mesh.symmetry
    if sym in ("half", "quarter"):
        dx, dy = mirror_asymmetry_mm(topo.fit())
        worst = dx if sym == "half" else max(dx, dy)
        if worst > MIRROR_TOLERANCE_MM:
            planes = "x = 0" if sym == "half" else "x = 0 and y = 0"
            raise InputError("mesh.symmetry", f"'{sym}' needs an elevation map mirror-symmetric "
                             f"about {planes} (the fit differs from its mirror image by "
                             f"{worst * 1e3:.3g} um); use 'full' or 'auto'")
