"""VTK XML files for ParaView: the trusswork (lines), the anterior surface (quads) and the
.pvd collection of a run's levels. Arrays are base64 "binary": formatting ASCII costs far more
(docs/performance.md)."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np

from ..analysis import optics
from ..analysis.clinical import anterior_state
from .files import atomic_write_text


VTK_TYPES = {"Float64": "<f8", "Int64": "<i8", "Int32": "<i4", "UInt8": "u1"}
VTU_HEADER = ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" '
              'byte_order="LittleEndian" header_type="UInt64">\n')


def vtk_array(values, vtk_type: str, name: str = "", components: int = 1) -> str:
    """One VTK XML DataArray, format "binary": base64 of a UInt64 byte count then the raw
    little-endian values."""
    raw = np.ascontiguousarray(np.ravel(values), dtype=VTK_TYPES[vtk_type]).tobytes()
    data = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    label = f' Name="{name}"' if name else ""
    return (f'<DataArray type="{vtk_type}"{label} NumberOfComponents="{components}" '
            f'format="binary">{data}</DataArray>')


def vtu_cells(connectivity: np.ndarray, vtk_cell_type: int) -> str:
    """The <Cells> block for cells of one type; connectivity (cells, nodes per cell)."""
    n, k = connectivity.shape
    return ("<Cells>\n" + vtk_array(connectivity, "Int64", "connectivity") + "\n"
            + vtk_array(k * np.arange(1, n + 1), "Int64", "offsets") + "\n"
            + vtk_array(np.full(n, vtk_cell_type), "UInt8", "types") + "\n</Cells>\n")


class TrussVTU:
    """The trusswork of every level as a VTK unstructured grid of lines: reference points with
    the displacement as point data (use ParaView's Warp By Vector). The points, cells and kinds
    are the same at every level, so they are encoded once."""

    def __init__(self, nodes: np.ndarray, pairs: np.ndarray, kind: np.ndarray):
        self.head = (VTU_HEADER + f'<UnstructuredGrid><Piece NumberOfPoints="{len(nodes)}" '
                     f'NumberOfCells="{len(pairs)}">\n'
                     f"<Points>{vtk_array(nodes, 'Float64', components=3)}</Points>\n"
                     + vtu_cells(np.asarray(pairs), 3))
        self.tail = (vtk_array(kind, "Int32", "kind") + "\n</CellData>\n</Piece></UnstructuredGrid>"
                     "</VTKFile>\n")

    def __call__(self, displacement: np.ndarray, stretch: np.ndarray, force: np.ndarray) -> str:
        return (self.head + '<PointData Vectors="displacement">'
                + vtk_array(displacement, "Float64", "displacement", 3)
                + '</PointData>\n<CellData Scalars="stretch">\n'
                + vtk_array(stretch, "Float64", "stretch") + "\n" + vtk_array(force, "Float64", "force_N")
                + "\n" + self.tail)


def pvd(entries: list[tuple[float, str]]) -> str:
    rows = "\n".join(f'<DataSet timestep="{t:g}" file="{f}"/>' for t, f in entries)
    return f'<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n{rows}\n</Collection>\n</VTKFile>\n'


def anterior_surface_vtu(grid, displacement, state=None) -> str:
    """The anterior surface (quads on the reference nodes, displacement as point data) with the
    axial and tangential power and the column thickness of the last level at its nodes. state:
    `anterior_state` of the grid at this displacement, if the caller has it."""
    positions = grid.nodes + displacement
    surf, thick = state if state is not None else anterior_state(grid, displacement, grid.params.symmetry)
    quads = grid.facets["anterior"]
    ids = np.unique(quads)
    local = np.full(len(grid.nodes), -1)
    local[ids] = np.arange(len(ids))
    x, y = positions[ids, 0], positions[ids, 1]
    axial = optics.power_D(surf.surface, x, y, "axial")
    tangential = optics.power_D(surf.surface, x, y, "tangential")
    by_column = np.full((grid.params.n_meridian + 1,) * 2, np.nan)
    by_column[thick.i.ravel(), thick.j.ravel()] = thick.thickness_mm.ravel()
    t = by_column[grid.node_ijs[ids, 0], grid.node_ijs[ids, 1]]

    point_data = [vtk_array(displacement[ids], "Float64", "displacement", 3), vtk_array(axial, "Float64", "axial_power_D"),
                  vtk_array(tangential, "Float64", "tangential_power_D"), vtk_array(t, "Float64", "thickness_mm")]
    return (VTU_HEADER + f'<UnstructuredGrid><Piece NumberOfPoints="{len(ids)}" NumberOfCells="{len(quads)}">\n'
            f"<Points>{vtk_array(grid.nodes[ids], 'Float64', components=3)}</Points>\n"
            + vtu_cells(local[quads], 9)
            + '<PointData Vectors="displacement">\n' + "\n".join(point_data)
            + "\n</PointData>\n</Piece></UnstructuredGrid></VTKFile>\n")


def write_anterior_surface(path: Path, grid, displacement, state=None) -> None:
    atomic_write_text(path, anterior_surface_vtu(grid, displacement, state))
