"""The grid's node columns: the N_L + 1 nodes (i, j, s = 0..N_L) through the thickness at one
in-plane grid point, posterior (s = 0) to anterior (s = N_L). The grid is built with them
straight along the inward anterior normal and equally spaced (`grid.py`); an unloaded or
ablated reference keeps the topology, so a column is a polyline.

Depth below the anterior surface, at a node, is the length of its column's polyline from the
anterior node down to it. The mesh's trilinear (Q1) map interpolates it exactly along every
column edge, so the Q1 interpolant of the nodal depths is the mesh's own through-thickness
coordinate (what a CXL zone's depth is measured in: `constitutive.crosslinking`)."""

from __future__ import annotations

import numpy as np


def column_nodes(grid) -> np.ndarray:
    """(n_columns, N_L + 1) node indices, each row a column from s = 0 (posterior) up."""
    nl = grid.params.n_layers
    return np.arange(len(grid.nodes)).reshape(nl + 1, -1).T  # grid order: i, then j, then s


def node_depths(grid, nodes: np.ndarray | None = None) -> np.ndarray:
    """Depth of every node below its column's anterior node (mm), along the column."""
    x = grid.nodes if nodes is None else np.asarray(nodes, dtype=float)
    cols = column_nodes(grid)
    seg = np.linalg.norm(np.diff(x[cols], axis=1), axis=2)          # (c, N_L), segment s..s+1
    below_top = np.concatenate([np.cumsum(seg[:, ::-1], axis=1)[:, ::-1], np.zeros((len(cols), 1))], axis=1)
    depth = np.empty(len(x))
    depth[cols] = below_top
    return depth


def point_on_columns(points: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Positions at column parameters zeta in [0, N_L] on columns given as (c, N_L + 1, 3) node
    positions: piecewise linear between nodes (zeta = s at node s)."""
    nl = points.shape[1] - 1
    k = np.clip(np.floor(zeta).astype(int), 0, nl - 1)
    frac = (zeta - k)[:, None]
    rows = np.arange(len(points))
    at = points[rows, k] + frac * (points[rows, k + 1] - points[rows, k])
    return np.where((zeta >= nl)[:, None], points[:, nl], at)  # the anterior node itself, exactly


def redistribute(points: np.ndarray, zeta_top: np.ndarray) -> np.ndarray:
    """New column nodes (c, N_L + 1, 3): equally spaced in the column parameter between the
    posterior node (zeta 0) and zeta_top, on the same polyline (so on its material)."""
    nl = points.shape[1] - 1
    out = np.empty_like(points)
    for s in range(nl + 1):
        out[:, s] = point_on_columns(points, zeta_top * s / nl)
    return out
