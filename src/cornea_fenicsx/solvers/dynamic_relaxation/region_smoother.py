"""The V-cycle's finest smoother made to solve a soft region exactly: `damaged_region_solve`.

Where the damage field reaches d = 1 the tissue keeps only its bulk modulus (MODEL.md §7): no
collagen, no crosslinks, no shear. Its isochoric modes then cost almost no energy. Point
smoothers (SOR) and GAMG's rigid-body aggregates cannot reduce them: on the keratoconus demo's
first level κ(BK) = 825, against 57 for the healthy cornea (`benchmarks/dr_spectrum.py`).

Here the finest level's smoother is, inside its Chebyshev iteration, the symmetric product

    y₁ = S b,   y₂ = y₁ + E A_RR⁻¹ Eᵀ (b − A y₁),   y = y₂ + S (b − A y₂),

S the local symmetric SOR sweep and E the region's dofs: so the V-cycle stays symmetric. It is
PETSc's symmetric-multiplicative PCCOMPOSITE of [SOR, the region's LU], without the composite's
two residuals of the whole level: the region's needs only its own rows (A_RN, N the columns
they touch), and the last sweep starts from y₂ (MatSOR with a guess is y₂ + S (b − A y₂)).
The iterates are the composite's to round-off, for less work (docs/dynamic-relaxation.md).

The region is one block, all of it on rank 0 (`MultigridMass` gathers it): an exact solve on
the whole region is a projection in the energy norm, and the smoother a contraction; one block
per rank, summed, was not (DR diverged on 2 ranks). The Chebyshev bounds are estimated with
that smoother, at its first use. On the keratoconus demo κ(BK) falls to ~44 and DR's
iterations from 2,526 to 820 (docs/dynamic-relaxation.md). The block grows with the region:
~800 dofs on the demo's half 26 × 3 mesh, ~17k on 120 × 5.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from petsc4py import PETSc

_FIRST_SWEEP = PETSc.Mat.SORType.LOCAL_SYMMETRIC_SWEEP | PETSc.Mat.SORType.ZERO_INITIAL_GUESS
_SWEEP = PETSc.Mat.SORType.LOCAL_SYMMETRIC_SWEEP


class RegionSmoother:
    """PCPython context: SOR, the region's exact solve, SOR (module docstring). It owns its
    submatrices, scatters, work vectors and the region's KSP; `destroy` (PETSc calls it when
    the PC is destroyed) frees them."""

    def __init__(self, region: PETSc.IS):
        self.region = region
        self._A: Optional[PETSc.Mat] = None
        self._columns: Optional[PETSc.IS] = None
        self._sub: Optional[list] = None  # [A_RN, A_RR], sequential, on rank 0
        self._ksp: Optional[PETSc.KSP] = None
        self._work: list = []

    def setUp(self, pc: PETSc.PC) -> None:
        """(Re)extract A_RN and A_RR from the operator and factor A_RR: at every new tangent."""
        _, self._A = pc.getOperators()
        if self._columns is None:
            self._set_layout(self._A)
        self._sub = self._A.createSubMatrices([self.region, self.region], [self._columns, self.region],
                                              submats=self._sub)
        if self._ksp is not None:
            self._ksp.setOperators(self._sub[1])
            self._ksp.setUp()  # LU of the new block

    def _set_layout(self, A: PETSc.Mat) -> None:
        """The columns the region's rows touch, the scatters to them, the work vectors and the
        block's KSP (preonly + LU, no options read: its settings are this module's)."""
        n = A.getSize()[0] if self.region.getLocalSize() else 0
        everything = PETSc.IS().createStride(n, 0, 1, comm=PETSc.COMM_SELF)
        (rows,) = A.createSubMatrices([self.region], [everything])
        columns = np.unique(rows.getValuesCSR()[1]).astype(PETSc.IntType)
        for obj in (rows, everything):
            obj.destroy()
        self._columns = PETSc.IS().createGeneral(columns, comm=PETSc.COMM_SELF)
        x = A.createVecRight()
        self._y_columns = PETSc.Vec().createSeq(len(columns), comm=PETSc.COMM_SELF)
        self._b_region, self._r_region, self._d_region = (
            PETSc.Vec().createSeq(self.region.getLocalSize(), comm=PETSc.COMM_SELF) for _ in range(3))
        self._to_columns = PETSc.Scatter().create(x, self._columns, self._y_columns, None)
        self._to_region = PETSc.Scatter().create(x, self.region, self._b_region, None)
        self._work = [x, self._y_columns, self._b_region, self._r_region, self._d_region,
                      self._to_columns, self._to_region]
        if self.region.getLocalSize():
            ksp = PETSc.KSP().create(PETSc.COMM_SELF)
            ksp.setType(PETSc.KSP.Type.PREONLY)
            ksp.getPC().setType(PETSc.PC.Type.LU)
            self._ksp = ksp

    def apply(self, pc: PETSc.PC, b: PETSc.Vec, y: PETSc.Vec) -> None:
        A = self._A
        A.SOR(b, y, sortype=_FIRST_SWEEP)  # y = S b
        forward, insert, add = PETSc.ScatterMode.FORWARD, PETSc.InsertMode.INSERT, PETSc.InsertMode.ADD
        self._to_columns.scatter(y, self._y_columns, insert, forward)
        self._to_region.scatter(b, self._b_region, insert, forward)
        if self._ksp is not None:  # r_R = b_R − A_RN y, d_R = A_RR⁻¹ r_R
            self._sub[0].mult(self._y_columns, self._r_region)
            self._r_region.aypx(-1.0, self._b_region)
            self._ksp.solve(self._r_region, self._d_region)
        self._to_region.scatter(self._d_region, y, add, PETSc.ScatterMode.REVERSE)
        A.SOR(b, y, sortype=_SWEEP)  # y += S (b − A y)

    def destroy(self, pc: PETSc.PC) -> None:
        for obj in [*self._work, *(self._sub or []), self._ksp, self._columns]:
            if obj is not None:
                obj.destroy()
        self._work, self._sub, self._ksp, self._columns = [], None, None, None


def solve_region_in_finest_smoother(ksp: PETSc.KSP, region: PETSc.IS) -> None:
    """Make the finest smoother of `ksp` (set up, PC GAMG) solve `region` exactly (module
    docstring). Once per KSP: when GAMG sets the V-cycle up again for a new tangent, the
    smoother stays, and its block is factored again from the new matrix."""
    pc = ksp.getPC()
    smoother = pc.getMGSmoother(pc.getMGLevels() - 1)
    spc = smoother.getPC()
    if spc.getType() == PETSc.PC.Type.PYTHON:
        return
    spc.setType(PETSc.PC.Type.PYTHON)
    spc.setPythonContext(RegionSmoother(region))
    smoother.setUp()
