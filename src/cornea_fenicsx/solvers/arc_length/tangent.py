"""The tangent K = ∂R/∂u of a model with one direct factorisation (MUMPS LDLᵀ or LU) and the
two back-solves of the bordering method; the negative pivots of the LDLᵀ factors.

Why a KSP of its own and not SNES: a corrector step of the arc-length method solves two
systems with the same K (−K⁻¹R and K⁻¹f), and the step length of the load comes from the
constraint, not from a line search; the factorisation at a converged point serves both its
stability (inertia) and the next step's predictor. The options live under the solver's own
prefix, in the global database only while PETSc reads them (`petsc_options.scoped`)."""

from __future__ import annotations

import math

from petsc4py import PETSc

from .. import petsc_options


class FactorisationFailed(RuntimeError):
    """The tangent could not be factored or a back-solve failed (e.g. an exactly singular K)."""


class TangentSystem:
    """K of `model` and its KSP (`preonly` + MUMPS). `factor(x)` assembles and factors K at x,
    `solve(b, y)` gives y = K⁻¹b with those factors, `negative_pivots()` their inertia."""

    def __init__(self, model, petsc: dict, want_inertia: bool):
        self.model = model
        self.symmetric = petsc.get("pc_type") == "cholesky"
        self.want_inertia = want_inertia and self.symmetric
        self.K = model.create_matrix()
        self.prefix = petsc_options.unique_prefix("arclength")
        self._petsc = petsc
        ksp = PETSc.KSP().create(model.comm)
        ksp.setOptionsPrefix(self.prefix)
        ksp.setOperators(self.K)
        with petsc_options.scoped(self.prefix, petsc):
            ksp.setFromOptions()
        self.ksp = ksp

    def factor(self, x) -> None:
        """Assemble K at x (at the model's current load) and factor it."""
        self.model.jacobian(x, self.K)
        try:
            with petsc_options.scoped(self.prefix, self._petsc):
                self.ksp.setOperators(self.K)
                self.ksp.setUp()
        except PETSc.Error as err:
            raise FactorisationFailed(f"factorisation failed: {str(err).splitlines()[0]}") from None
        failed = self.ksp.getPC().getFailedReason()
        if failed != 0:
            raise FactorisationFailed(f"factorisation failed (PETSc PC failed reason {failed})")

    def solve(self, b, y) -> None:
        """y = K⁻¹ b with the current factors; FactorisationFailed on a failed or non-finite solve."""
        try:
            with petsc_options.scoped(self.prefix, self._petsc):
                self.ksp.solve(b, y)
        except PETSc.Error as err:
            raise FactorisationFailed(f"back-solve failed: {str(err).splitlines()[0]}") from None
        if self.ksp.getConvergedReason() < 0 or not math.isfinite(y.norm()):
            raise FactorisationFailed(f"back-solve failed (KSP reason {self.ksp.getConvergedReason()})")

    def negative_pivots(self) -> int | None:
        """The number of negative pivots of the current LDLᵀ factors (MUMPS INFOG(12), with
        ICNTL(13) = 1 so that it counts the root front's too in parallel): by Sylvester's law
        of inertia, K's number of negative eigenvalues (the unit Dirichlet rows add none).
        None for LU or when the inertia was not asked for.

        INFOG(12) rather than MatGetInertia: PETSc's MatGetInertia also wants the zero pivots,
        which needs MUMPS's null-pivot detection (ICNTL(24) = 1), a change of the factorisation
        near a limit point that the count does not need."""
        if not self.want_inertia:
            return None
        return int(self.ksp.getPC().getFactorMatrix().getMumpsInfog(12))

    def close(self) -> None:
        for obj in (self.ksp, self.K):
            if obj is not None:
                obj.destroy()
        self.ksp = self.K = None
