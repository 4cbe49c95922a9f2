"""Result files, each written atomically (temporary file in the same directory, then rename),
so a reader never sees a half-written file and a rerun never mixes old and new content.

Rank 0 writes; gathered arrays are in grid node order (the order of `cornea export`'s nodes).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from ..geometry.reference_nodes import NODES_FORMAT


@contextlib.contextmanager
def atomic_file(path: Path):
    """A binary file to write `path` through: a temporary file in the same directory, renamed
    onto `path` when the block ends, removed if it raises. Streamed into, a large file (a
    mirrored solution.npz at 1M dofs: ~70 MB) needs no copy of itself in memory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are for sharing
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    with atomic_file(path) as fh:
        fh.write(data)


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


def write_npz(path: Path, compress: bool = True, **arrays) -> None:
    """compress=False for a file rewritten at every level (deflate costs ~7x the write). Deflated
    at level 1: float arrays come out 7 % larger than at numpy's level 6 in 0.6x the time."""
    import zipfile

    with atomic_file(path) as fh:  # (streamed: no in-memory copy of the file)
        if not compress:
            np.savez(fh, **arrays)
            return
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
            for name, value in arrays.items():  # (as np.savez_compressed writes them)
                with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


def write_curve_csv(path: Path, steps: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["iop_mmHg", "apex_displacement_mm", "central_thickness_mm", "iterations"])
    writer.writerow([0.0, 0.0, steps[0]["reference_central_thickness_mm"] if steps else "", 0])
    for s in steps:
        writer.writerow([s["iop_mmHg"], f"{s['apex_displacement_mm']:.12g}",
                         f"{s['central_thickness_mm']:.12g}", s["iterations"]])
    atomic_write_text(path, buf.getvalue())


def write_reference_nodes(path: Path, nodes: np.ndarray, params, **extra) -> None:
    """Write a reference_nodes file (atomically) that `check_reference_nodes` accepts."""
    with atomic_file(path) as fh:
        np.savez(fh, nodes=np.asarray(nodes, dtype=float), n_meridian=np.array(params.n_meridian),
                 n_layers=np.array(params.n_layers), symmetry=np.array(params.symmetry),
                 format=np.array(NODES_FORMAT), **{k: np.asarray(v) for k, v in extra.items()})
