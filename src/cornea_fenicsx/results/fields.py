"""The ParaView fields of a run: displacement and damage (VTX, ADIOS2), the trusswork per level
(VTU + .pvd) and the anterior surface of the last level, written into a temporary folder and
moved to DIR/fields when the run ends."""

from __future__ import annotations

import shutil
from pathlib import Path

import dolfinx.io

from .files import atomic_write_text
from .vtk import pvd, truss_vtu, write_anterior_surface


class FieldWriter:
    """ParaView fields, written into a temporary folder and moved to DIR/fields at the end."""

    def __init__(self, model, outdir: Path, enabled: bool):
        self.model, self.enabled = model, enabled
        self.final = outdir / "fields"
        self.tmp = outdir / ".fields.tmp"
        self.entries = []
        self.vtx = None
        self.last_displacement = None
        if not enabled:
            return
        comm = model.cmesh.comm
        if comm.rank == 0:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp.mkdir(parents=True)
        comm.barrier()
        self.vtx = dolfinx.io.VTXWriter(comm, self.tmp / "displacement.bp",
                                        [model.u, model.damage_function()], engine="BP4")

    def write(self, iop_mmHg: float, displacement) -> None:
        if not self.enabled:
            return
        self.last_displacement = displacement
        self.vtx.write(iop_mmHg)
        state = self.model.gather_truss_state()
        if state is None or displacement is None:
            return
        tw = self.model.trusswork
        name = f"trusses_{len(self.entries):03d}.vtu"
        text = truss_vtu(self.model.cmesh.grid.nodes, displacement, tw.nodes, tw.kind, *state)
        atomic_write_text(self.tmp / name, text)
        self.entries.append((iop_mmHg, name))

    def close(self) -> None:
        if not self.enabled:
            return
        self.vtx.close()
        comm = self.model.cmesh.comm
        if comm.rank == 0:
            if self.entries:
                atomic_write_text(self.tmp / "trusses.pvd", pvd(self.entries))
            if self.last_displacement is not None:
                write_anterior_surface(self.tmp / "anterior_surface.vtu", self.model.cmesh.grid,
                                       self.last_displacement)
            shutil.rmtree(self.final, ignore_errors=True)
            self.tmp.rename(self.final)
        comm.barrier()
