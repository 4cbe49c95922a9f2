"""The ParaView fields of a run: displacement and damage (VTX, ADIOS2), the trusswork per level
(VTU + .pvd: results/truss_series.py) and the anterior surface of the last level, written into
a temporary folder and moved to DIR/fields when the run ends.

Given the whole cornea's grid (`whole`), a reduced model's fields are shown on the whole
cornea: the displacement and damage on a dolfinx mesh of the whole grid, the trusses of the
whole trusswork with the part's stretches and forces (results/mirror.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

import dolfinx
import dolfinx.io

from ..fem.dofmap import GridDofMap
from ..fem.forms import damage_field
from ..fem.mesh import display_mesh
from . import truss_series
from .files import atomic_write_text
from .mirror import mirror_vectors
from .vtk import pvd, write_anterior_surface

# Beyond this many trusses the truss files are written in line even beside a plot worker: the
# pipe's copy of each level's state would cost about what it saves, and its frames memory.
BESIDE_MAX_TRUSSES = 1 << 18


class _WholeCornea:
    """The whole cornea's mesh and displacement Function, filled from the part."""

    def __init__(self, model, geometry, grid):
        self.part, self.grid, self.comm = model.cmesh.grid, grid, model.cmesh.comm
        cmesh = display_mesh(geometry, grid, self.comm)
        V = dolfinx.fem.functionspace(cmesh.mesh, ("Lagrange", 1, (3,)))
        self.u = dolfinx.fem.Function(V, name="displacement")
        self.damage = damage_field(cmesh, 1, model.damage)
        self.node_of_dof = GridDofMap(cmesh, V).node_of_dof

    def set(self, displacement):
        """The whole displacement (every rank) from the part's (rank 0), into the Function."""
        whole = mirror_vectors(self.part, self.comm.bcast(displacement, root=0))
        self.u.x.array[:] = whole[self.node_of_dof].ravel()
        return whole


class FieldWriter:
    """ParaView fields, written into a temporary folder and moved to DIR/fields at the end.
    whole: (geometry, the whole cornea's grid) to show a reduced model on the whole cornea
    (vertex-valued models: 'q1', 'q1-sri'), or None to show the part solved. beside: on rank 0,
    a callable that runs (function, args, cost) jobs in order in another process (a plot
    worker's), which then writes the truss files and moves the folder; None: in line."""

    def __init__(self, model, outdir: Path, enabled: bool, whole=None, beside=None):
        self.model, self.enabled = model, enabled
        small = model.trusses is not None and len(model.trusswork.kind) <= BESIDE_MAX_TRUSSES
        self.beside = beside if small else None
        self.final = outdir / "fields"
        self.tmp = outdir / ".fields.tmp"
        self.entries = []
        self.vtx = self.whole = None
        self.last_displacement = None
        if not enabled:
            return
        comm = model.cmesh.comm
        if comm.rank == 0:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp.mkdir(parents=True)
        comm.barrier()
        if whole is not None and model.params.degree == 1:
            self.whole = _WholeCornea(model, *whole)
            functions = [self.whole.u, self.whole.damage]
        else:
            functions = [model.u, model.damage_function()]
        self.vtx = dolfinx.io.VTXWriter(comm, self.tmp / "displacement.bp", functions, engine="BP4")

    @property
    def grid(self):
        """The grid the fields are shown on: the whole cornea's, or the part solved."""
        return self.whole.grid if self.whole is not None else self.model.cmesh.grid

    def write(self, iop_mmHg: float, displacement) -> None:
        """The level's fields; `displacement`: the part's, in grid order, on rank 0."""
        if not self.enabled:
            return
        if self.whole is not None:
            displacement = self.whole.set(displacement)
        self.last_displacement = displacement
        self.vtx.write(iop_mmHg)
        state = self.model.gather_truss_state()
        if state is None or self.model.cmesh.comm.rank != 0:
            return
        name = f"trusses_{len(self.entries):03d}.vtu"
        setup = None if self.entries else (self.model.cmesh.grid, self.model.trusswork,
                                           self.whole.grid if self.whole is not None else None)
        self._run("write_level", (self.tmp, name, displacement, *state, setup))
        self.entries.append((iop_mmHg, name))

    def _run(self, function: str, args: tuple) -> None:
        """truss_series.function(*args): beside (in order with the levels before), or here."""
        if self.beside is not None:
            self.beside([(f"results.truss_series:{function}", args, 0.1)])
        else:
            getattr(truss_series, function)(*args)

    def close(self, anterior_state=None) -> None:
        """Write the collection and the anterior surface of the last level, and move the fields
        to DIR/fields. anterior_state: that level's `anterior_state` on `self.grid`, if known."""
        if not self.enabled:
            return
        self.vtx.close()
        comm = self.model.cmesh.comm
        if comm.rank == 0:
            if self.entries:
                atomic_write_text(self.tmp / "trusses.pvd", pvd(self.entries))
            if self.last_displacement is not None:
                write_anterior_surface(self.tmp / "anterior_surface.vtu", self.grid, self.last_displacement,
                                       anterior_state)
            self._run("move_fields", (self.tmp, self.final))  # (beside: once the truss files are)
        comm.barrier()
