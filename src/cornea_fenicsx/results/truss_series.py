"""The trusswork's VTU series of a run: fields/trusses_NNN.vtu, one per level, the stretch and
force of every truss shown (mirrored onto the whole cornea's trusswork for a reduced model).

`FieldWriter` (results/fields.py) gathers each level's truss state and hands it here: in line,
or, beside a run with a plot worker, as jobs "results.truss_series:write_level" that the
worker runs in order; it then also moves the finished fields folder to DIR/fields
(`move_fields`). The run's own process, whose time is the solve's, then keeps only the
gathering; this module is pure numpy."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..microstructure.trusswork import build_trusswork
from .files import atomic_write_text
from .mirror import mirror_truss_map
from .vtk import TrussVTU


class TrussSeries:
    """The VTU files of one run's trusswork. Shown on `whole` (the whole cornea's grid) for a
    reduced model, else on the part solved."""

    def __init__(self, part_grid, part_trusswork, whole=None):
        grid, trusswork = part_grid, part_trusswork
        self.index = self.ratio = None
        if whole is not None:
            grid, trusswork = whole, build_trusswork(whole)
            self.index, self.ratio = mirror_truss_map(part_grid, part_trusswork, trusswork)
        self.vtu = TrussVTU(grid.nodes, trusswork.nodes, trusswork.kind)

    def write(self, path: Path, displacement: np.ndarray, stretch: np.ndarray, force: np.ndarray) -> None:
        """One level's file; `displacement` on the grid shown, stretch and force the part's."""
        if self.index is not None:
            stretch, force = stretch[self.index], force[self.index] * self.ratio
        atomic_write_text(path, self.vtu(displacement, stretch, force))


_SERIES: dict[str, TrussSeries] = {}  # this process's series, by the fields folder they write to


def write_level(folder, name: str, displacement, stretch, force, setup=None) -> None:
    """Write folder/name; setup: (part grid, part trusswork, whole grid or None), with a
    series' first level (the series is then kept for the folder's later levels)."""
    if setup is not None:
        _SERIES[str(folder)] = TrussSeries(*setup)
    _SERIES[str(folder)].write(Path(folder) / name, displacement, stretch, force)


def move_fields(folder, final) -> None:
    """Move the finished fields folder onto `final` (a previous run's removed first)."""
    _SERIES.pop(str(folder), None)
    shutil.rmtree(final, ignore_errors=True)
    Path(folder).rename(final)
