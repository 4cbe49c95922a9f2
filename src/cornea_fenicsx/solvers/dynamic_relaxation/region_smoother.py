"""The V-cycle's finest smoother made to solve a soft region exactly: `damaged_region_solve`.

Where the damage field reaches d = 1 the tissue keeps only its bulk modulus (MODEL.md §7): no
collagen, no crosslinks, no shear. Its isochoric modes then cost almost no energy. Point
smoothers (SOR) and GAMG's rigid-body aggregates cannot reduce them: on the keratoconus demo's
first level κ(BK) = 825, against 57 for the healthy cornea (`benchmarks/dr_spectrum.py`).

Here the finest level's smoother is, inside its Chebyshev iteration: SOR, then an exact (LU)
solve on the region's dofs, then SOR again (PCCOMPOSITE, symmetric multiplicative, so the
V-cycle stays symmetric). The region is one additive-Schwarz block, all of it on rank 0
(`MultigridMass` gathers it): an exact solve on the whole region is a projection in the energy
norm, and the smoother a contraction; one block per rank, summed, was not (DR diverged on 2
ranks). The Chebyshev bounds are estimated with that smoother, at its first use. On the keratoconus demo κ(BK)
falls to ~44 and DR's iterations from 2,526 to 820 (docs/dynamic-relaxation.md). The block
grows with the region: ~800 dofs on the demo's half 26 × 3 mesh, ~17k on 120 × 5.
"""

from __future__ import annotations

from petsc4py import PETSc


def solve_region_in_finest_smoother(ksp: PETSc.KSP, region: PETSc.IS) -> None:
    """Make the finest smoother of `ksp` (set up, PC GAMG) solve `region` exactly (module
    docstring). Once per KSP: when GAMG sets the V-cycle up again for a new tangent, the
    smoother stays, and its block is factored again from the new matrix."""
    pc = ksp.getPC()
    smoother = pc.getMGSmoother(pc.getMGLevels() - 1)
    spc = smoother.getPC()
    if spc.getType() == PETSc.PC.Type.COMPOSITE:
        return
    A, P = smoother.getOperators()
    spc.setType(PETSc.PC.Type.COMPOSITE)
    spc.setCompositeType(PETSc.PC.CompositeType.SYMMETRIC_MULTIPLICATIVE)
    spc.addCompositePCType(PETSc.PC.Type.SOR)
    spc.addCompositePCType(PETSc.PC.Type.ASM)
    block = spc.getCompositePC(1)
    block.setASMLocalSubdomains(1, [region], [region])
    block.setASMType(PETSc.PC.ASMType.BASIC)  # one block per rank, no overlap: no restriction
    spc.setUp()
    block.setOperators(A, P)
    block.setUp()  # makes the block's own KSP, which is then told to factor
    for sub in block.getASMSubKSP():
        sub.setType(PETSc.KSP.Type.PREONLY)
        sub.getPC().setType(PETSc.PC.Type.LU)
    smoother.setUp()
