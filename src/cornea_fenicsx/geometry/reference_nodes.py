"""A reference configuration given node by node (`[mesh] reference_nodes`): a .npz whose array
`nodes` holds every grid node's reference coordinates (mm) in grid order (`grid.py`; the
order of `solution.npz` and `cornea export`) for exactly the scene's n_meridian, n_layers and
symmetry. It replaces the node positions the geometry would give (the topology, tags and
trusswork are the grid's); `cornea unload` writes one (the stress-free configuration).
Checked when the scene is validated; the mesh cache is keyed by its content (sha256).
"""

from __future__ import annotations

import functools

import numpy as np

from ..errors import InputError
from ..inputs import stat_key
from .biconic import CorneaGeometry
from .grid import MeshParameters, StructuredGrid, build_grid, corner_scaled_jacobians

PLANE_TOLERANCE_MM = 1e-9    # symmetry-plane nodes of a reference_nodes file must lie in the plane
NODES_FORMAT = "cornea-fenicsx/reference-nodes/1"


def expected_node_count(params) -> int:
    n, nl = params.n_meridian, params.n_layers
    side = {"full": n + 1, "half": n // 2 + 1, "quarter": n // 2 + 1}
    ni = side[params.symmetry]
    nj = n + 1 if params.symmetry in ("full", "half") else n // 2 + 1
    return ni * nj * (nl + 1)


def check_reference_nodes(params) -> None:
    """Validate `params.reference_nodes` for these mesh parameters (raises InputError naming
    'reference_nodes'; MeshParameters prefixes 'mesh.')."""
    if params.reference_nodes:
        reference_nodes(params)


def reference_nodes(params) -> np.ndarray:
    """The validated (n, 3) reference node array of `params.reference_nodes` (read-only)."""
    path = params.reference_nodes
    if params.symmetry == "auto":
        raise InputError("reference_nodes", "needs an explicit mesh.symmetry (full, half or "
                         "quarter): the node file is for one grid")
    try:
        key = stat_key(path)
    except OSError as err:
        raise InputError("reference_nodes", f"cannot read {path} ({err.strerror})") from None
    return _checked_nodes(*key, params.n_meridian, params.n_layers, params.symmetry)


@functools.lru_cache(maxsize=16)
def _checked_nodes(path, mtime_ns, size, n_meridian, n_layers, symmetry) -> np.ndarray:
    def bad(why):
        return InputError("reference_nodes", f"{path}: {why}")

    try:
        with np.load(path, allow_pickle=False) as data:
            if "nodes" not in data.files:
                raise bad(f"no array 'nodes' (arrays: {', '.join(data.files) or 'none'})")
            nodes = np.array(data["nodes"])
            meta = {k: data[k].item() for k in ("n_meridian", "n_layers", "symmetry") if k in data.files}
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001  (not an npz, truncated, pickled objects, ...)
        raise bad(f"is not a readable .npz file ({type(err).__name__}: {err})") from None
    params = MeshParameters(n_meridian, n_layers, symmetry)
    for k, v in meta.items():
        if v != getattr(params, k):
            raise bad(f"was written for {k} = {v!r}, the scene has {getattr(params, k)!r}")
    expected = (expected_node_count(params), 3)
    if nodes.shape != expected:
        raise bad(f"'nodes' has shape {nodes.shape}; mesh n_meridian = {n_meridian}, n_layers = "
                  f"{n_layers}, symmetry '{symmetry}' needs {expected}")
    if not np.issubdtype(nodes.dtype, np.floating) and not np.issubdtype(nodes.dtype, np.integer):
        raise bad(f"'nodes' must hold numbers (dtype {nodes.dtype})")
    nodes = nodes.astype(float)
    if not np.all(np.isfinite(nodes)):
        raise bad("'nodes' must be finite (found NaN or inf)")
    grid = build_grid(CorneaGeometry(), params)
    n = n_meridian
    for axis, name in ((0, "x"), (1, "y")):
        if symmetry == "full" or (symmetry == "half" and axis == 1):
            continue
        plane = 2 * grid.node_ijs[:, axis] == n
        off = np.max(np.abs(nodes[plane, axis]), initial=0.0)
        if off > PLANE_TOLERANCE_MM:
            raise bad(f"symmetry-plane nodes must have {name} = 0 (off by up to {off:.3g} mm)")
    jac = corner_scaled_jacobians(nodes, grid.hexes)
    if not np.all(jac > 0):
        raise bad("the nodes do not form valid hexahedra (a non-positive corner Jacobian): "
                  "they are not in grid order or the shape is tangled")
    nodes.setflags(write=False)
    return nodes


def reference_grid(geometry, params: MeshParameters) -> StructuredGrid:
    """The grid of `geometry`, its nodes replaced by the `params.reference_nodes` file if set."""
    nodes = reference_nodes(params) if params.reference_nodes else None
    return build_grid(geometry, params, nodes=nodes)
