"""The hexahedral cornea mesh: the structured grid written as a gmsh model, cached as .msh, and
distributed with dolfinx (from the grid: the same cells, nodes and tags as the .msh) with its
tags and each vertex's grid indices (i, j, s).

The grid itself (node positions, hexahedra, boundary quads) is computed in `geometry/grid.py`; gmsh
holds it as discrete entities with physical groups — one volume group per layer (tag = layer
number k) and one surface group per boundary — so the .msh file is self-describing and can be
opened in gmsh or any other code. dolfinx reorders and partitions nodes; the input index of
every geometry node is its index in grid order, which is how the grid indices survive
(asserted against coordinates on load).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..geometry.biconic import CorneaGeometry
from ..geometry.grid import MeshParameters, StructuredGrid, mean_shape_factor, min_scaled_jacobian
from ..geometry.reference_nodes import reference_grid
from ..inputs import file_sha256

FACET_TAGS = {"posterior": 1, "anterior": 2, "limbus": 3, "symmetry_x": 4, "symmetry_y": 5}
GMSH_HEX, GMSH_QUAD = 5, 3
DEFAULT_CACHE = Path(os.environ.get("CORNEA_MESH_CACHE", Path(__file__).resolve().parents[3] / "meshes"))


def cache_key(geometry: CorneaGeometry, params: MeshParameters) -> str:
    """Everything that shapes the mesh, hashed: the cache file name."""
    mesh = asdict(params)
    nodes_file = mesh.pop("reference_nodes", "")  # keyed by content, not path
    table = {"geometry": asdict(geometry), "mesh": mesh, "format": 1}
    if nodes_file:
        table["reference_nodes_sha256"] = file_sha256(nodes_file)
    blob = json.dumps(table, sort_keys=True)
    digest = hashlib.sha256(blob.encode()).hexdigest()[:12]
    return f"cornea-M{params.n_meridian}-L{params.n_layers}-{params.symmetry}-{digest}"


def write_msh(grid: StructuredGrid, path: Path) -> None:
    """Write the grid as a gmsh model to `path`, atomically (write, then rename)."""
    import gmsh

    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.msh")  # unique: ranks may race
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("cornea")
        tags = np.arange(1, len(grid.nodes) + 1)
        layers = grid.cell_ijk[:, 2]
        for k in np.unique(layers):
            gmsh.model.addDiscreteEntity(3, int(k))
        gmsh.model.mesh.addNodes(3, 1, tags, grid.nodes.ravel())
        next_elem = 1
        for k in np.unique(layers):
            hexes = grid.hexes[layers == k]
            etags = np.arange(next_elem, next_elem + len(hexes))
            next_elem += len(hexes)
            gmsh.model.mesh.addElementsByType(int(k), GMSH_HEX, etags, (hexes + 1).ravel())
            gmsh.model.addPhysicalGroup(3, [int(k)], int(k), name=f"layer_{k}")
        for name, quads in grid.facets.items():
            tag = FACET_TAGS[name]
            gmsh.model.addDiscreteEntity(2, tag)
            etags = np.arange(next_elem, next_elem + len(quads))
            next_elem += len(quads)
            gmsh.model.mesh.addElementsByType(tag, GMSH_QUAD, etags, (quads + 1).ravel())
            gmsh.model.addPhysicalGroup(2, [tag], tag, name=name)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.write(str(tmp))
    finally:
        gmsh.finalize()
    os.replace(tmp, path)


@dataclass
class CorneaMesh:
    """A cornea mesh in dolfinx, with its tags, grid and the grid indices of local vertices."""

    geometry: CorneaGeometry
    params: MeshParameters
    grid: StructuredGrid                 # the whole grid (every rank holds it: it is small)
    mesh: object                         # dolfinx.mesh.Mesh
    cell_tags: object                    # layer number k = 1..N_L
    facet_tags: object                   # FACET_TAGS
    node_grid_index: np.ndarray          # geometry node (local) -> index into grid.nodes
    msh_path: Path

    @property
    def comm(self):
        return self.mesh.comm


def create(geometry: CorneaGeometry, params: MeshParameters, comm=None,
           cache_dir: Path | None = None) -> CorneaMesh:
    """Build the cornea mesh and distribute it over `comm`; its .msh is written to the cache
    if absent (for gmsh, ParaView, other codes: the run itself does not read it back).

    The dolfinx mesh and its tags are made from the grid directly, as dolfinx would read them
    from the .msh: the same cells in the same order (by layer), the same nodes, the same tags
    (`tests/fem/test_mesh_dolfinx.py` compares the two). Reading it through gmsh cost every
    run gmsh's import and the file's parse, ~0.1 s of the demo's start."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD if comm is None else comm
    grid = reference_grid(geometry, params)
    cache_dir = Path(cache_dir or DEFAULT_CACHE)
    path = cache_dir / (cache_key(geometry, params) + ".msh")
    if comm.rank == 0 and not path.exists():  # (every COMM_SELF rank writes: the rename is atomic)
        cache_dir.mkdir(parents=True, exist_ok=True)
        write_msh(grid, path)
    comm.barrier()
    msh, cell_tags, facet_tags = _mesh_of_grid(grid, comm)
    node_grid_index = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)
    error = np.max(np.abs(msh.geometry.x - grid.nodes[node_grid_index]), initial=0.0)
    if error > 1e-10:  # dolfinx's node numbering differs from the one assumed here
        raise RuntimeError(f"mesh nodes do not match the grid after loading (error {error:g})")
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    return CorneaMesh(geometry, params, grid, msh, cell_tags, facet_tags, node_grid_index, path)


def _mesh_of_grid(grid: StructuredGrid, comm):
    """(dolfinx mesh, cell tags = layer k, facet tags = FACET_TAGS) of the grid, distributed from
    rank 0 as `dolfinx.io.gmsh.model_to_mesh` distributes the .msh `write_msh` makes of it."""
    import dolfinx.graph
    import dolfinx.mesh
    from dolfinx.io.utils import distribute_entity_data

    keep = _rank0_rows(comm)
    order = np.argsort(grid.cell_ijk[:, 2], kind="stable")  # by layer, as write_msh adds them
    hexes, layers = grid.hexes[order][keep], grid.cell_ijk[order, 2][keep]
    quads = np.concatenate(list(grid.facets.values()))[keep]
    quad_tags = np.concatenate([np.full(len(q), FACET_TAGS[name]) for name, q in grid.facets.items()])[keep]
    msh = _distributed_hexes(hexes, grid.nodes[keep], comm)
    tags = []
    for dim, entities, values in ((3, hexes, layers), (2, quads, quad_tags)):
        local, local_values = distribute_entity_data(msh, dim, entities.astype(np.int64), values.astype(np.int32))
        msh.topology.create_connectivity(dim, 3)
        tags.append(dolfinx.mesh.meshtags_from_entities(
            msh, dim, dolfinx.graph.adjacencylist(local), local_values.astype(np.int32, copy=False)))
    return msh, tags[0], tags[1]


def _rank0_rows(comm) -> slice:
    """Every row on rank 0, none elsewhere: the ranks hold the grid; dolfinx distributes rank 0's."""
    return slice(None) if comm.rank == 0 else slice(0)


def _distributed_hexes(hexes: np.ndarray, nodes: np.ndarray, comm):
    """A dolfinx mesh of hexahedra given in gmsh's node order (rank 0's; empty elsewhere)."""
    import basix.ufl
    import dolfinx.mesh
    from dolfinx.io.gmsh import cell_perm_array

    perm = cell_perm_array(dolfinx.mesh.CellType.hexahedron, 8)  # gmsh -> dolfinx order
    element = basix.ufl.element("Lagrange", "hexahedron", 1, shape=(3,))
    return dolfinx.mesh.create_mesh(comm, hexes[:, perm].astype(np.int64), element, nodes)


def display_mesh(geometry: CorneaGeometry, grid: StructuredGrid, comm) -> CorneaMesh:
    """The grid's hexahedra as a dolfinx mesh made directly, without gmsh, tags or a cache file:
    to show fields on a grid that is not solved (the whole cornea of a reduced model), where
    reading a .msh through gmsh took as long as ten levels' fields."""
    keep = _rank0_rows(comm)
    msh = _distributed_hexes(grid.hexes[keep], grid.nodes[keep], comm)
    node_grid_index = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)
    return CorneaMesh(geometry, grid.params, grid, msh, None, None, node_grid_index, None)


def with_nodes(cmesh: CorneaMesh, nodes: np.ndarray) -> CorneaMesh:
    """The same dolfinx mesh, its node coordinates overwritten in place by `nodes` (every grid
    node, grid order, on every rank): no remeshing. Forms read the geometry at assembly time,
    so a model built afterwards (its trusswork, facet normals and areas) sees the new shape;
    models built before must not be used again. The returned CorneaMesh shares the dolfinx mesh
    and tags and carries a grid with the new nodes (what the trusswork is built from)."""
    import dataclasses

    nodes = np.asarray(nodes, dtype=float)
    if nodes.shape != cmesh.grid.nodes.shape:
        raise ValueError(f"nodes must have shape {cmesh.grid.nodes.shape} (got {nodes.shape})")
    cmesh.mesh.geometry.x[:, :3] = nodes[cmesh.node_grid_index]
    return dataclasses.replace(cmesh, grid=dataclasses.replace(cmesh.grid, nodes=nodes.copy()))


def read_msh(path: Path, comm):
    """Read a .msh on rank 0 (quietly) and distribute it with dolfinx (its MeshData)."""
    import gmsh
    import dolfinx.io.gmsh

    model = None
    if comm.rank == 0:
        gmsh.initialize(interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        model = gmsh.model
    try:
        return dolfinx.io.gmsh.model_to_mesh(model, comm, 0, gdim=3)
    finally:
        if comm.rank == 0:
            gmsh.finalize()


def mesh_report(grid: StructuredGrid, geometry: CorneaGeometry) -> dict:
    """The numbers `cornea mesh --json` prints (serial, from the grid)."""
    n, nl = grid.params.n_meridian, grid.params.n_layers
    ijs = grid.node_ijs
    apex = (ijs[:, 0] * 2 == n) & (ijs[:, 1] * 2 == n)
    top, bottom = grid.nodes[apex & (ijs[:, 2] == nl)], grid.nodes[apex & (ijs[:, 2] == 0)]
    ring = grid.nodes[(ijs[:, 2] == nl) & ((ijs[:, 0] == 0) | (ijs[:, 0] == n) |
                                           (ijs[:, 1] == 0) | (ijs[:, 1] == n))]
    r = np.hypot(ring[:, 0], ring[:, 1])
    report = {
        "n_meridian": n, "n_layers": nl, "symmetry": grid.params.symmetry,
        "nodes": int(len(grid.nodes)), "cells": int(len(grid.hexes)),
        "mean_shape_factor": mean_shape_factor(grid.nodes, grid.hexes),
        "min_scaled_jacobian": min_scaled_jacobian(grid.nodes, grid.hexes),
        "apex_elevation_mm": float(np.mean(-ring[:, 2])),
        "diameter_mm": float(2 * r.mean()),
        "facets": {name: int(len(q)) for name, q in grid.facets.items()},
    }
    if len(top):
        report["central_thickness_mm"] = float(np.linalg.norm(top[0] - bottom[0]))
    return report
