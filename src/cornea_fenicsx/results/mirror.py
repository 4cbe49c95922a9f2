"""Results of a reduced (half or quarter) model shown on the whole cornea, by reflection.

A half model solves x >= 0 (grid i >= N_M/2), a quarter x, y >= 0 (also j >= N_M/2); every
scene that allows one is mirror-symmetric about those planes (workflows/scene.py,
`cheapest_symmetry`). A node of the whole grid takes the values of its mirror image in the
solved part: positions and displacements change the sign of x about x = 0 (u_x is odd there)
and of y about y = 0; scalars are even. Nodes on a plane are their own image, so nothing is
duplicated. Pure numpy, in grid order (geometry/grid.py)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry.grid import StructuredGrid, build_grid, node_indices


def mirror_map(part: StructuredGrid) -> tuple[np.ndarray, np.ndarray]:
    """(source, sign): for every node of the whole grid, the index of its image in `part` and
    the (n, 3) signs of a vector's components there (-1 for x mirrored about x = 0, etc.)."""
    source, flip_i, flip_j = _mirror_rows(part)
    sign = np.ones((len(source), 3))
    sign[flip_i, 0] = -1.0
    sign[flip_j, 1] = -1.0
    return source, sign


def _mirror_rows(part: StructuredGrid):
    """(source, flip_x, flip_y): each whole-grid node's image in `part`, and whether it lies
    across x = 0, across y = 0."""
    n = part.params.n_meridian
    ijs = whole_node_ijs(part)
    lo_i, lo_j = part.node_ijs[:, 0].min(), part.node_ijs[:, 1].min()
    ni, nj = n + 1 - lo_i, n + 1 - lo_j
    flip_i, flip_j = ijs[:, 0] < lo_i, ijs[:, 1] < lo_j
    i = np.where(flip_i, n - ijs[:, 0], ijs[:, 0])
    j = np.where(flip_j, n - ijs[:, 1], ijs[:, 1])
    return (i - lo_i) + ni * ((j - lo_j) + nj * ijs[:, 2]), flip_i, flip_j


def whole_node_ijs(part: StructuredGrid) -> np.ndarray:
    """(i, j, s) of every node of the whole grid, in grid order: its `node_ijs`, without
    building it (a run's solution.npz needs no more of it)."""
    return node_indices(dataclasses.replace(part.params, symmetry="full"))


def mirror_vectors(part: StructuredGrid, values: np.ndarray) -> np.ndarray:
    """A vector field at the part's nodes, (..., n_part, 3), on the whole grid's nodes (one
    array of the result's size is made: at 1M dofs each is ~30 MB a level)."""
    source, flip_i, flip_j = _mirror_rows(part)
    whole = np.asarray(values, dtype=float)[..., source, :]  # (a copy: fancy indexing)
    whole[..., flip_i, 0] *= -1.0
    whole[..., flip_j, 1] *= -1.0
    return whole


def whole_grid(geometry, part: StructuredGrid) -> StructuredGrid:
    """The whole cornea's grid whose nodes are the part's reflected (so a reference given node
    by node is mirrored too); `part` itself when it is the whole grid."""
    if part.params.symmetry == "full":
        return part
    params = dataclasses.replace(part.params, symmetry="full", reference_nodes="")
    return build_grid(geometry, params, nodes=mirror_vectors(part, part.nodes))


def mirror_truss_map(part: StructuredGrid, part_trusses, whole_trusses) -> tuple[np.ndarray, np.ndarray]:
    """(index, area_ratio): for every truss of the whole grid's trusswork, its image in the
    part's trusswork, and the ratio of their reference areas (2 where the part's truss lies in a
    symmetry plane and carries half the area, else 1), which restores the whole truss's force."""
    source, _ = mirror_map(part)
    a, b = source[whole_trusses.nodes[:, 0]], source[whole_trusses.nodes[:, 1]]
    n = len(part.nodes)
    wanted = np.minimum(a, b) * n + np.maximum(a, b)
    have = part_trusses.nodes.min(axis=1) * n + part_trusses.nodes.max(axis=1)
    order = np.argsort(have)
    index = order[np.minimum(np.searchsorted(have[order], wanted), len(have) - 1)]
    if not np.array_equal(have[index], wanted):
        raise ValueError("the trusswork of the part is not the reflection of the whole's")
    return index, whole_trusses.area_mm2 / part_trusses.area_mm2[index]
