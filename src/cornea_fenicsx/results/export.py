"""`cornea export`: the discretised model as plain arrays for other codes (docs/export.md).

All node indices refer to `nodes`, which are in grid order (i fastest, then j, then s), the
same order as `solution.npz`'s displacement. Hexahedra are in VTK corner order.
"""

from __future__ import annotations

import numpy as np

from ..geometry.grid import MeshParameters
from ..geometry.reference_nodes import reference_grid
from ..microstructure.trusswork import build_trusswork

EXPORT_FORMAT = "cornea-fenicsx/export/1"


def model_arrays(geometry, mesh: MeshParameters) -> dict:
    """The arrays of docs/export.md for the grid of `geometry` and resolved mesh parameters."""
    grid = reference_grid(geometry, mesh)
    tw = build_trusswork(grid)
    ijs = grid.node_ijs
    limbus = np.unique(grid.facets["limbus"])
    arrays = {
        "format": np.array(EXPORT_FORMAT),
        "nodes": grid.nodes, "node_grid_index": ijs, "hexes": grid.hexes,
        "cell_layer": grid.cell_ijk[:, 2],
        "trusses": tw.nodes, "truss_kind": tw.kind.astype(np.int8), "truss_area": tw.area_mm2,
        "truss_length": tw.length_mm,
        "posterior_faces": grid.facets["posterior"], "anterior_faces": grid.facets["anterior"],
        "limbus_nodes": limbus, "posterior_limbus_nodes": limbus[ijs[limbus, 2] == 0],
    }
    for name in ("symmetry_x", "symmetry_y"):
        if name in grid.facets:
            arrays[f"{name}_nodes"] = np.unique(grid.facets[name])
    return arrays
