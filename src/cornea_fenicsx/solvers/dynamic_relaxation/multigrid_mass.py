"""A preconditioner as the fictitious mass of dynamic relaxation: ``mass = "multigrid"``.

The iteration count of DR is set by the condition number of M⁻¹K (`solver.py`): the slowest
mode decays like e^{−ω₀t} with ω₀Δt ≈ 2/√(safety κ). A diagonal or column-block mass leaves κ
growing with the mesh (the stiffest mode follows the smallest element, the softest does not).
Here M⁻¹ is one algebraic-multigrid V-cycle of the tangent, M⁻¹ = c⁻¹ B with B the V-cycle
(PETSc GAMG, rigid-body near-nullspace, symmetric SOR smoothing, exact coarse solve): a
symmetric positive definite approximation of K⁻¹ whose quality does not depend on the mesh
size, so neither do κ(M⁻¹K) nor the iteration count.

* **What stays DR.** The state is updated explicitly on PETSc vectors and the residual is
  evaluated matrix-free, as for every mass. Only the V-cycle holds an assembled matrix (the
  tangent at the mass's state): there is no factorisation, no Krylov basis and no line search.
* **No M, only M⁻¹.** The V-cycle gives M⁻¹ r, never M x. So the solver tracks the momentum
  p = M v by the same recurrence as the velocity; kinetic energies are ½ vᵀp. After a refresh
  within a solve the new M's momentum is unknown and the integration restarts from rest
  (``momentum`` returns False).
* **Scale.** A symmetric V-cycle with a convergent smoother satisfies 0 < λ(BK) ≤ 1 (the
  two-grid theory), so ``mass_scale = "bound"`` takes θ = 1.2 (1 and a margin for the tissue
  stiffening along the solve: BOUND_THETA) and M = safety·(Δt²/4)·θ·B⁻¹.
  ``"lanczos"`` estimates θ ≈ λ_max(BK) by ``lanczos_steps`` steps of preconditioned CG (the
  Lanczos process of BK, in PETSc), from the sign pattern of the residual: on the cornea
  θ = 0.9999, the tangent's bound without the margin. The on-growth rule (a) of `solver.py`
  covers the state moving further from the tangent the V-cycle was built on, and a refresh
  re-uses GAMG's interpolation pattern.
* **A damaged region** (d > 0, `damaged_region_solve`): the finest smoother also solves its
  dofs exactly (`region_smoother.py`); a bulk-only cone otherwise leaves κ(BK) ~800.
* **The hierarchy kept between solves** (`assemble_for_solve`). A solve starts with the
  tangent of its start state on the finest level (its smoother, the region's block), but
  keeps GAMG's aggregates, interpolation and Galerkin coarse operators (their set-up is ~40 %
  of a mass's cost) while the tangent's energy along a probe, the state of the last full
  set-up, is within ``HIERARCHY_REUSE``-fold of its energy then. The coarse levels carry the
  smooth modes, and the state is the smoothest deformation: it measures how far the coarse
  operators are from the tangent. Within a solve (rule (a), take-backs) every mass is set up
  in full.
* **Partitions.** GAMG's aggregates depend on the partition, so under MPI M differs from the
  serial M: the converged answers agree to the tolerance, not the iterates to round-off.

Options live under the object's own PETSc prefix, set only while PETSc reads them.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from petsc4py import PETSc

from .. import petsc_options
from .mass import ScaledMass, assemble_tangent
from .options import DynamicRelaxationOptions
from .region_smoother import solve_region_in_finest_smoother

# The V-cycle. SOR (PETSc's local symmetric sweep) inside the default Chebyshev level solver:
# a symmetric smoother, and on the cornea 8x fewer DR iterations than GAMG's default Jacobi
# (κ(BK) 16 against 125 at 17k dofs; docs/dynamic-relaxation.md).
# That V-cycle with GAMG's own coarse end (no graph threshold, coarsening to 50 equations):
# the two-grid mass's coarse solve, measured so up to 1M dofs.
V_CYCLE_GAMG_COARSE_END = {
    "ksp_type": "cg",
    "pc_type": "gamg",
    "mg_levels_pc_type": "sor",
    "pc_gamg_reuse_interpolation": True,
}
# The V-cycle mass's coarse end: the coarsening stops at ≤ 400 equations, solved exactly. On
# the N_M = 26 meshes that is two levels, the coarse one (330 equations on the keratoconus demo)
# by LU instead of Chebyshev-SOR and an LU of 42 equations below it: 6 % fewer DR iterations on
# the keratoconus demo (669 -> 631) and 2 % on the healthy ramp (786 -> 767), for a cheaper
# V-cycle, and the same 151 at 1M dofs (docs/dynamic-relaxation.md, "The coarse end of the
# V-cycle"; a graph threshold of 0.02 as well gave 620 there but 187 at 1M)
V_CYCLE_OPTIONS = {**V_CYCLE_GAMG_COARSE_END, "pc_gamg_coarse_eq_limit": 400}


MAX_STIFFENINGS = 3  # heavier masses (rule (a)) before a new V-cycle
# θ of mass_scale = "bound": the two-grid bound λ(BK) ≤ 1 of the tangent the V-cycle was built
# on, plus 20 % for the collagen stiffening along the solve (exp(k2 (λ-1)²)): the secant
# stiffness the explicit steps see exceeds that tangent. With θ = 1 rule (a) fired at
# ω²Δt² ≈ 3.7-3.8 against the bound 3.64 in most levels, each firing a heavier mass
# mid-transient or a new V-cycle started from rest (measured: docs/dynamic-relaxation.md,
# "The margin θ = 1.2"; θ from 1.1 to 1.3 gave much the same)
BOUND_THETA = 1.2
# the hierarchy of the last full set-up is kept at a solve's start while z'Kz is within this
# factor of its value then (z the state of that set-up). Measured (docs/dynamic-relaxation.md,
# "The hierarchy kept between solves"): with 2 the iteration counts of the healthy ramp and
# the keratoconus demo are those of a full set-up at every level (789 -> 786, 671 -> 669);
# a hierarchy kept for 8 levels regardless cost the ramp's last levels 94 and 89 against 66, 63
HIERARCHY_REUSE = 2.0


class MultigridMass(ScaledMass):
    """M⁻¹ = one GAMG V-cycle of the tangent, scaled (module docstring). The interface of
    `mass.FictitiousMass` that the solver uses, with ``apply`` replaced by ``momentum``.

    tangent(u, K)   fills the caller's ``tangent_matrix`` K at u.
    near_nullspace  the rigid-body modes (a PETSc NullSpace), or None.
    region_dofs     global indices of this rank's dofs the finest smoother solves exactly
                    (`region_smoother.py`; with ``damaged_region_solve``), or None.
    It owns its KSP (and so the V-cycle) and the region's IS; ``close()`` destroys them.
    """

    ksp_options = V_CYCLE_OPTIONS  # under the KSP's prefix while PETSc reads them

    def __init__(self, options: DynamicRelaxationOptions, tangent, tangent_matrix: PETSc.Mat,
                 near_nullspace: Optional[PETSc.NullSpace] = None,
                 region_dofs: Optional[np.ndarray] = None):
        super().__init__(options)  # scale: c in M = c B⁻¹
        self.tangent, self.K = tangent, tangent_matrix
        self.near_nullspace = near_nullspace
        self.region = self._region(region_dofs)
        self.prefix = petsc_options.unique_prefix("dr_multigrid")
        self._ksp: Optional[PETSc.KSP] = None
        self.diag = None  # no diagonal to show: M is not formed
        self._vectors = None  # the layout the mass was made for
        self._stiffenings = 0  # `stiffen` calls since the last V-cycle
        self._probe: Optional[PETSc.Vec] = None  # the state of the last full set-up (≠ 0)
        self._probe_energy = math.nan  # z'Kz then
        self.hierarchy_reuses = 0  # solves started on a kept hierarchy

    def _region(self, dofs) -> Optional[PETSc.IS]:
        """The region's IS: all its dofs on rank 0, none elsewhere (one exact block solve is a
        projection, blocks on several ranks summed would not be); None where the region is
        empty (decided collectively)."""
        comm = self.K.getComm().tompi4py()
        local = np.zeros(0, dtype=PETSc.IntType) if dofs is None else np.asarray(dofs, dtype=PETSc.IntType)
        if not self.options.damaged_region_solve or comm.allreduce(len(local)) == 0:
            return None
        parts = comm.gather(local, root=0)
        block = np.sort(np.concatenate(parts)).astype(PETSc.IntType) if comm.rank == 0 else local[:0]
        return PETSc.IS().createGeneral(block, comm=PETSc.COMM_SELF)

    @property
    def stability_bound(self) -> float:
        return 4.0 / self.factor

    def fit(self, u: PETSc.Vec) -> bool:
        """False when the layout changed (then there is no mass to reuse)."""
        same = self._vectors == u.getSizes()
        self._vectors = u.getSizes()
        return same and self._ksp is not None

    def apply_inverse(self, r: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = M⁻¹ r = B r / c."""
        self._ksp.getPC().apply(r, out)
        out.scale(1.0 / self.scale)

    def momentum(self, v: PETSc.Vec, p: PETSc.Vec) -> bool:
        """p = M v cannot be formed: False (the solver restarts from rest)."""
        return False

    def stiffen(self, omega_dt_sq: float) -> Optional[float]:
        """Rule (a) saw ω²Δt² = omega_dt_sq > 4/safety: make M heavier by the factor that puts
        that mode back at the bound, without a new V-cycle (the tangent stiffens as the
        collagen engages; a set-up costs ~10 V-cycles and a Lanczos estimate). Only
        ``MAX_STIFFENINGS`` times per V-cycle, then None: the caller builds a new one."""
        if self._stiffenings >= MAX_STIFFENINGS:
            return None
        self._stiffenings += 1
        factor = omega_dt_sq * self.factor / 4.0
        self.scale *= factor
        return factor

    def slow_down(self, factor: float) -> bool:
        """M ← factor·M until the next assembly (a step taken back, solver.py): True."""
        self.scale *= factor
        self.slowdown *= factor
        return True

    def make_heavier(self, factor: float) -> None:
        """M ← factor·M, now and for every later V-cycle (stiffness damping switched on)."""
        self.factor *= factor
        self.scale *= factor
        self.scale_floor *= factor

    def assemble(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """The V-cycle of the tangent at u, and its scale (r: the residual at u, the start of
        the Lanczos estimate)."""
        self._reset()
        self._assemble_tangent(u)
        self._set_up_cycle(u)
        self._set_scale(r)

    def assemble_for_solve(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """The mass a solve starts with: the tangent at u on the finest level, on the kept
        hierarchy while it is close enough (module docstring), else `assemble`'s."""
        self._forget_scale_floor()
        if self._ksp is None or self._probe is None:
            return self.assemble(u, r)
        self._reset()
        self._assemble_tangent(u)
        energy = self._energy(self._probe)
        ratio = energy / self._probe_energy if self._probe_energy > 0 else math.inf
        if not (1.0 / HIERARCHY_REUSE <= ratio <= HIERARCHY_REUSE):
            self._set_up_cycle(u)
        else:
            self._refresh_finest_level()
            self.hierarchy_reuses += 1
        self._set_scale(r)

    def _forget_scale_floor(self) -> None:
        """With mass_scale = "bound" a solve starts without the floor rule (a) learnt in earlier
        solves: the bound holds for the tangent of its own start state, and an instability met
        at another state would keep every later mass heavier (keratoconus with the predictor
        off: ω²Δt² = 101 at 6 mmHg made the six later levels' masses 290× heavier, ~1,000
        iterations each against ~80). A Lanczos scale keeps its floor (the estimate may fall
        short again)."""
        if self.options.mass_scale == "bound":
            self.scale_floor = 0.0

    def _reset(self) -> None:
        self.ready = False
        self._ritz_min = math.nan
        self._stiffenings = 0
        self.slowdown = 1.0

    def _set_up_cycle(self, u: PETSc.Vec) -> None:
        """GAMG set up in full on the tangent in K; u (≠ 0) becomes the probe."""
        ksp = self._ksp if self._ksp is not None else self._create_ksp()
        ksp.getPC().setReusePreconditioner(False)
        ksp.setOperators(self.K)
        with petsc_options.scoped(self.prefix, self.ksp_options):
            ksp.setUp()  # GAMG reads its level options here
        if self.region is not None:
            solve_region_in_finest_smoother(ksp, self.region)
        if u.norm(PETSc.NormType.INFINITY) > 0.0:
            if self._probe is None:
                self._probe = u.duplicate()
            u.copy(self._probe)
            self._probe_energy = self._energy(self._probe)

    def _refresh_finest_level(self) -> None:
        """The new K on the finest level only: its smoother reads K itself (the same Mat),
        the region's block is factored again; the coarse levels stay."""
        pc = self._ksp.getPC()
        pc.setReusePreconditioner(True)
        smoother = pc.getMGSmoother(pc.getMGLevels() - 1).getPC()
        if smoother.getType() == PETSc.PC.Type.PYTHON:
            smoother.getPythonContext().setUp(smoother)

    def _energy(self, z: PETSc.Vec) -> float:
        w = z.duplicate()
        try:
            self.K.mult(z, w)
            return z.dot(w)
        finally:
            w.destroy()

    def _set_scale(self, r: PETSc.Vec) -> None:
        """c in M = c B⁻¹ from θ ≈ λ_max(BK): the Lanczos estimate or BOUND_THETA."""
        o = self.options
        theta = self._lanczos_lambda_max(r) if o.mass_scale == "lanczos" else None
        theta = BOUND_THETA if theta is None else theta
        self.scale = max(self.factor * o.time_step**2 / 4.0 * theta, self.scale_floor)
        self.ready = True

    def _assemble_tangent(self, u: PETSc.Vec) -> None:
        assemble_tangent(self.tangent, self.K, u)
        if self.near_nullspace is not None:
            self.K.setNearNullSpace(self.near_nullspace)

    def _create_ksp(self) -> PETSc.KSP:
        ksp = PETSc.KSP().create(self.K.getComm())
        ksp.setOptionsPrefix(self.prefix)
        with petsc_options.scoped(self.prefix, self.ksp_options):
            ksp.setFromOptions()
        # the Lanczos estimate: CG run to lanczos_steps (no norm, so no convergence test)
        ksp.setComputeSingularValues(True)
        ksp.setTolerances(rtol=1e-30, atol=0.0, max_it=self.options.lanczos_steps)
        ksp.setNormType(PETSc.KSP.NormType.NONE)
        self._ksp = ksp
        return ksp

    def _lanczos_lambda_max(self, r: PETSc.Vec) -> Optional[float]:
        """λ_max(BK) from ``lanczos_steps`` steps of CG preconditioned by the V-cycle (PETSc's
        Lanczos estimate from the CG coefficients), right-hand side the residual's sign
        pattern; None when there is nothing to estimate (r = 0)."""
        ksp = self._ksp
        b, x = r.duplicate(), r.duplicate()
        try:
            b.setArray(np.sign(r.getArray(readonly=True)))
            if b.norm() == 0.0:
                return None
            x.set(0.0)
            with petsc_options.scoped(self.prefix, self.ksp_options):
                ksp.solve(b, x)
            emax, emin = ksp.computeExtremeSingularValues()
            self._ritz_min = float(emin) if math.isfinite(emin) and emin > 0 else math.nan
            return float(emax) if math.isfinite(emax) and emax > 0 else None
        finally:
            b.destroy()
            x.destroy()

    def close(self) -> None:
        for obj in (self._ksp, self.region, self._probe):
            if obj is not None:
                obj.destroy()
        self._ksp = self.region = self._probe = None
        self.ready = False

