"""A two-grid cycle as the fictitious mass, holding no assembled fine tangent: ``mass = "two-grid"``.

The V-cycle mass (`multigrid_mass.py`) holds the fine tangent and GAMG's hierarchy on it: at
1M dofs that is most of DR's memory, as much as Newton + GAMG's (docs/performance.md). Here
M⁻¹ = c⁻¹ B with B one symmetric two-grid cycle:

* **fine level:** Chebyshev(2) smoothing preconditioned by the tangent's column blocks (the
  node columns through the thickness, dense and inverted), on the tangent's *action*: the
  fine tangent is never assembled, only its column blocks (~m entries a row, m = 3 (N_L + 1),
  read once and freed);
* **coarse level:** the same scene on the grid of N_M / 2 (nested: `fem/grid_transfer.py`),
  its tangent assembled at the injected state and solved by one GAMG V-cycle (the options of
  the V-cycle mass), prolonged bilinearly (P) and restricted by Pᵀ.

B is symmetric positive definite (Chebyshev with a damped, convergent smoothing, the same
before and after the coarse correction, and an SPD coarse solve). On the healthy quarter its
κ(BK) is ~18–25 from 5k to 67k dofs, against the V-cycle's 9–12 (`benchmarks/dr_two_grid.py`):
~1.4× the DR iterations, mesh-independent, for ~4 tangent actions a cycle. A damaged region
is not solved exactly here (`damaged_region_solve` is the V-cycle's): use the V-cycle mass on
keratoconus.

What the solver needs of the coarse level (`TwoGridLevels`): the fine model's matrix-free
tangent (set_state, mult, column_blocks), the coarse model (the solvers' `Model` protocol),
P and the injection of a fine state into the coarse model (`coarse_state`).
Everything else is `MultigridMass`'s: the scale θ ≈ λ_max(BK) (Lanczos by CG with B, or
BOUND_THETA), rule (a)'s stiffenings, steps taken back, the momentum restart.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from petsc4py import PETSc

from .. import petsc_options
from .multigrid_mass import V_CYCLE_GAMG_COARSE_END, MultigridMass
from .options import DynamicRelaxationOptions

# the coarse solve: one V-cycle of the coarse tangent with the V-cycle mass's smoother (preonly:
# one application), but GAMG's own coarse end: this mass was measured so up to 1M dofs, and the
# V-cycle mass's limit of 400 equations was chosen on fine grids; the fine smoother: Chebyshev
# steps on the column blocks, their interval [0.1, 1.1] of the top eigenvalue of D⁻¹K (GAMG's
# default smoothing interval), estimated by CG (D⁻¹K is self-adjoint in D: fewer work vectors
# than the default GMRES keeps)
COARSE_OPTIONS = {**V_CYCLE_GAMG_COARSE_END, "ksp_type": "preonly"}
SMOOTHING_STEPS = 2
SMOOTHER_OPTIONS = {"ksp_chebyshev_esteig": "0,0.1,0,1.1", "esteig_ksp_type": "cg"}
BLOCKS_AT_ONCE = 1 << 12  # column blocks inverted at once (~10 MB of temporaries at N_L = 5)


class TangentOperator(Protocol):
    def set_state(self, x) -> None: ...
    def mult(self, w, y) -> None: ...
    def column_blocks(self) -> tuple[np.ndarray, np.ndarray]: ...


class TwoGridLevels(Protocol):
    """fine: the fine model's matrix-free tangent; coarse: the coarse model; P: coarse → fine;
    coarse_state(x_fine, x_coarse): the coarse model at the injected fine state."""

    fine: TangentOperator
    coarse: object
    P: PETSc.Mat

    def coarse_state(self, x_fine, x_coarse) -> None: ...


class _Action:
    """MatPython context: y = K w by the fine tangent's action."""

    def __init__(self, tangent: TangentOperator):
        self.tangent = tangent

    def mult(self, mat, w, y) -> None:
        self.tangent.mult(w, y)


class _ColumnBlocks:
    """PCPython context: y = D⁻¹ x, D the column blocks (index (b, m), -1 padding)."""

    def __init__(self):
        self.index = self.inverse = None

    def set(self, index: np.ndarray, blocks: np.ndarray) -> None:
        """Invert the blocks in place, BLOCKS_AT_ONCE at a time (no second array of them)."""
        for start in range(0, len(blocks), BLOCKS_AT_ONCE):
            blocks[start:start + BLOCKS_AT_ONCE] = np.linalg.inv(blocks[start:start + BLOCKS_AT_ONCE])
        self.index, self.inverse = index, blocks

    def apply(self, pc, x, y) -> None:
        n = x.getLocalSize()
        padded = np.zeros(n + 1)  # index -1 reads and writes the pad at n
        padded[:n] = x.getArray(readonly=True)
        out = np.zeros(n + 1)
        out[self.index] = np.einsum("bij,bj->bi", self.inverse, padded[self.index])
        y.getArray()[:] = out[:n]


class TwoGridMass(MultigridMass):
    """M⁻¹ = one two-grid cycle, scaled (module docstring); `MultigridMass`'s interface. It
    owns its KSP (the cycle), the action's shell, the coarse tangent and state; `close()`
    destroys them (the levels stay the caller's)."""

    ksp_options = {"ksp_type": "cg"}

    def __init__(self, options: DynamicRelaxationOptions, levels: TwoGridLevels):
        super(MultigridMass, self).__init__(options)  # ScaledMass: scale c in M = c B⁻¹
        self.levels = levels
        coarse = levels.coarse
        self.K = coarse.create_matrix()  # the coarse tangent
        self._x_coarse = coarse.create_vector()
        self._coarse_nullspace, self._nullspace_storage = coarse.rigid_body_modes()
        self.region = None
        self.prefix = petsc_options.unique_prefix("dr_two_grid")
        self._ksp = None
        self._shell = None
        self._blocks = _ColumnBlocks()
        self.diag = None
        self._vectors = None
        self._stiffenings = 0
        self._probe = None  # (MultigridMass's; every solve sets the cycle up in full here)
        self.hierarchy_reuses = 0

    def assemble(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """The cycle of the tangent at u: the column blocks and the fine action at u, the coarse
        tangent at u injected; then the scale (r: the residual at u)."""
        self.ready = False
        self._ritz_min = np.nan
        self._stiffenings = 0
        self.slowdown = 1.0
        fine = self.levels.fine
        fine.set_state(u)
        self._blocks.inverse = None  # (the old blocks' memory free for the new ones)
        self._blocks.set(*fine.column_blocks())
        self.levels.coarse_state(u, self._x_coarse)
        self.levels.coarse.jacobian(self._x_coarse, self.K)
        self.K.setNearNullSpace(self._coarse_nullspace)
        ksp = self._ksp if self._ksp is not None else self._create_cycle(u)
        # a new state of the operator (a shell's assembly does not mark one): the PC is set up
        # again, Chebyshev estimates its interval again and GAMG rebuilds the coarse V-cycle
        self._shell.stateIncrease()
        ksp.setOperators(self._shell)
        with petsc_options.scoped(ksp.getPC().getMGCoarseSolve().getOptionsPrefix(), COARSE_OPTIONS):
            ksp.setUp()  # GAMG reads its level options here
        self._set_scale(r)

    def assemble_for_solve(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """Every solve sets the cycle up in full (its coarse tangent is the cycle's own)."""
        self._forget_scale_floor()
        self.assemble(u, r)

    def _create_cycle(self, u: PETSc.Vec) -> PETSc.KSP:
        """The KSP whose PC is the cycle (CG for the Lanczos estimate, as the V-cycle mass's)."""
        n, N = u.getLocalSize(), u.getSize()
        self._shell = PETSc.Mat().createPython(((n, N), (n, N)), _Action(self.levels.fine), comm=u.getComm())
        self._shell.setUp()
        ksp = self._create_ksp()
        ksp.setOperators(self._shell)
        pc = ksp.getPC()
        pc.setType(PETSc.PC.Type.MG)
        pc.setMGLevels(2)
        pc.setMGType(PETSc.PC.MGType.MULTIPLICATIVE)
        pc.setMGInterpolation(1, self.levels.P)
        coarse = pc.getMGCoarseSolve()
        coarse.setOperators(self.K)
        with petsc_options.scoped(coarse.getOptionsPrefix(), COARSE_OPTIONS):
            coarse.setFromOptions()
        smoother = pc.getMGSmoother(1)
        smoother.setOperators(self._shell)
        smoother.setType(PETSc.KSP.Type.CHEBYSHEV)
        smoother.setTolerances(max_it=SMOOTHING_STEPS)
        with petsc_options.scoped(smoother.getOptionsPrefix(), SMOOTHER_OPTIONS):
            smoother.setFromOptions()
        smoother.setNormType(PETSc.KSP.NormType.NONE)
        smoother.getPC().setType(PETSc.PC.Type.PYTHON)
        smoother.getPC().setPythonContext(self._blocks)
        return ksp

    def close(self) -> None:
        super().close()
        for obj in (self._shell, self.K, self._x_coarse, self._coarse_nullspace):
            if obj is not None:
                obj.destroy()
        self._shell = self.K = self._x_coarse = self._coarse_nullspace = None
        self._nullspace_storage = None
