"""Result files, each written atomically (temporary file in the same directory, then rename),
so a reader never sees a half-written file and a rerun never mixes old and new content.

Rank 0 writes; gathered arrays are in grid node order (the order of `cornea export`'s nodes).
"""

from __future__ import annotations

import base64
import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are for sharing
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def write_json(path: Path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def write_npz(path: Path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def write_curve_csv(path: Path, steps: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["iop_mmHg", "apex_displacement_mm", "central_thickness_mm", "iterations"])
    writer.writerow([0.0, 0.0, steps[0]["reference_central_thickness_mm"] if steps else "", 0])
    for s in steps:
        writer.writerow([s["iop_mmHg"], f"{s['apex_displacement_mm']:.12g}",
                         f"{s['central_thickness_mm']:.12g}", s["iterations"]])
    atomic_write_text(path, buf.getvalue())


def _save_figure(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def finish_map(fig, ax, path: Path, title: str) -> None:
    """Label an en-face map (x NT, y SI, equal axes), title it, write it atomically, close it."""
    import matplotlib.pyplot as plt

    ax.set_aspect("equal")
    ax.set_xlabel("x, nasal-temporal (mm)")
    ax.set_ylabel("y, superior-inferior (mm)")
    ax.set_title(title)
    _save_figure(fig, path)
    plt.close(fig)


def plot_iop_apex(path: Path, steps: list[dict], title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    iop = [0.0] + [s["iop_mmHg"] for s in steps]
    apex = [0.0] + [s["apex_displacement_mm"] for s in steps]
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(apex, iop, "o-")
    ax.set_xlabel("apex displacement (mm)")
    ax.set_ylabel("IOP (mmHg)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    _save_figure(fig, path)
    plt.close(fig)


def si_section(grid, displacement: np.ndarray | None):
    """Anterior and posterior lines of the SI meridian section (x = 0): (y, z) arrays, sorted
    by y and mirrored to y < 0 for a quarter model."""
    n, nl = grid.params.n_meridian, grid.params.n_layers
    ijs = grid.node_ijs
    x = grid.nodes + (0 if displacement is None else displacement)
    lines = {}
    for name, s in (("anterior", nl), ("posterior", 0)):
        sel = (2 * ijs[:, 0] == n) & (ijs[:, 2] == s)
        y, z = x[sel, 1], x[sel, 2]
        if grid.params.symmetry == "quarter":
            y, z = np.concatenate([-y[::-1], y]), np.concatenate([z[::-1], z])
        order = np.argsort(y, kind="stable")
        lines[name] = (y[order], z[order])
    return lines


def plot_si_profile(path: Path, grid, displacement: np.ndarray, iop_mmHg: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2))
    for label, disp, style in (("reference", None, "--"), (f"{iop_mmHg:g} mmHg", displacement, "-")):
        for name, (y, z) in si_section(grid, disp).items():
            ax.plot(y, z, style, color="k" if disp is None else "tab:red", lw=1,
                    label=label if name == "anterior" else None)
    ax.set_xlabel("y, superior-inferior (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_aspect("equal")
    ax.legend(loc="lower center")
    ax.set_title("SI meridian section")
    _save_figure(fig, path)
    plt.close(fig)


VTK_TYPES = {"Float64": "<f8", "Int64": "<i8", "Int32": "<i4", "UInt8": "u1"}
VTU_HEADER = ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" '
              'byte_order="LittleEndian" header_type="UInt64">\n')


def vtk_array(values, vtk_type: str, name: str = "", components: int = 1) -> str:
    """One VTK XML DataArray, format "binary": base64 of a UInt64 byte count then the raw
    little-endian values (ASCII formatting cost ~10x more: 0.5 s a level for the trusswork)."""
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


def truss_vtu(nodes: np.ndarray, displacement: np.ndarray, pairs: np.ndarray, kind: np.ndarray,
              stretch: np.ndarray, force: np.ndarray) -> str:
    """The trusswork as a VTK unstructured grid of lines, reference points with the
    displacement as point data (use ParaView's Warp By Vector)."""
    return (VTU_HEADER + f'<UnstructuredGrid><Piece NumberOfPoints="{len(nodes)}" NumberOfCells="{len(pairs)}">\n'
            f"<Points>{vtk_array(nodes, 'Float64', components=3)}</Points>\n"
            + vtu_cells(np.asarray(pairs), 3)
            + '<PointData Vectors="displacement">' + vtk_array(displacement, "Float64", "displacement", 3)
            + '</PointData>\n<CellData Scalars="stretch">\n'
            + vtk_array(stretch, "Float64", "stretch") + "\n" + vtk_array(force, "Float64", "force_N") + "\n"
            + vtk_array(kind, "Int32", "kind") + "\n</CellData>\n</Piece></UnstructuredGrid></VTKFile>\n")


def pvd(entries: list[tuple[float, str]]) -> str:
    rows = "\n".join(f'<DataSet timestep="{t:g}" file="{f}"/>' for t, f in entries)
    return f'<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n{rows}\n</Collection>\n</VTKFile>\n'
