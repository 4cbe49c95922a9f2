"""Dynamic relaxation (DR) for R(u) = T(u) − F = 0 (MODEL.md §6, paper §2.4.4, Oakley & Knight 1995).

The static problem is replaced by the fictitious-time damped dynamics

    M ü + c M u̇ = F − T(u)  (=: R, the *out-of-balance force*; note R = −residual)

integrated by central differences with the damping term averaged over the step:

    v^{n+½} = [(2 − cΔt) v^{n−½} + 2Δt M⁻¹ R^n] / (2 + cΔt),   u^{n+1} = u^n + Δt v^{n+½},
    start (and restart)  v^{½} = (Δt/2) M⁻¹ R⁰          (i.e. v(0) = 0 at u⁰).

Everything is PETSc Vec/Mat operations on the caller's distributed layout; nothing is gathered.
The solver is generic: it knows only two callbacks,

* ``residual(u, r)`` fills ``r = T(u) − F`` (internal minus external, the sign convention of the
  rest of the package and of SNES). Rows of Dirichlet dofs must give 0, so those dofs never move.
* ``tangent(u, K)`` assembles the tangent stiffness ∂T/∂u into the caller's ``tangent_matrix``.
  It is used only for the masses built from it ("gershgorin", "block") and their Lanczos
  scaling; the solver calls ``K.zeroEntries()`` before and ``K.assemble()`` after it.

Fictitious mass (``options.mass``)
----------------------------------
``"gershgorin"``  m_ii = safety · (Δt²/4) · Σ_j |K_ij|, from the local CSR rows of the tangent
    (petsc4py does not wrap MatGetRowSumAbs). By Gershgorin's theorem every eigenvalue λ of
    M⁻¹K then satisfies λΔt² ≤ 4/safety < 4, the stability limit of the scheme above (its
    characteristic polynomial z² − (1 + a − bλ) z + a, a = (2 − cΔt)/(2 + cΔt),
    b = 2Δt²/(2 + cΔt), has |z| ≤ 1 iff λΔt² ≤ 4, for any 0 ≤ cΔt < 2). Since M ∝ Δt², the
    iterates do not depend on Δt at all: Δt = 1 is the natural choice. Rows that are entirely
    zero get the largest mass of the system (their residual should be zero anyway).
``"block"``  a block-diagonal mass, the tangent's own diagonal blocks scaled by one number:
    M = s B, B = blockdiag(K_II) over the caller's blocks I (``mass_blocks``: a global block id
    per local dof; a block may span ranks: its home rank gathers, inverts and sends back its
    rows, so M is the same on any partition), s = safety · (Δt²/4) · ‖B⁻¹K‖_∞ (computed as the
    largest row sum of |B⁻¹K| from a MatMatMult, max over ranks).
    Since ρ(B⁻¹K) ≤ ‖B⁻¹K‖_∞, again λΔt² ≤ 4/safety for every eigenvalue of M⁻¹K — the same
    guarantee as Gershgorin's, of which this is the block form (with 1×1 blocks it is the Jacobi
    diagonal under one scale factor). Worth it when whole blocks of dofs are stiffly coupled:
    the cornea adapter uses the node columns through the thickness, where the thin, nearly
    incompressible shell is stiffest, and the condition number of M⁻¹K drops ~10×
    (docs/dynamic-relaxation.md). A block that is not positive definite (a state past a
    material instability) falls back to its Gershgorin diagonal. M and M⁻¹ are block-diagonal
    AIJ Mats on the vectors' layout (one MatMult each per iteration); ``mass`` holds the
    diagonal of M for inspection. The ∞-norm bound is safe but loose (on the cornea it puts
    λ_maxΔt² near 0.6, not 3.6): use it with ``mass_scale = "lanczos"``.
``"cfl"``  the caller's lumped mass (the paper's rule ρ_e = E_e Δt²/h_e², row-lumped), given as
    ``cfl_mass``: either a Vec (fixed; refreshes are no-ops) or a callable ``cfl_mass(u, m)``
    that fills the Vec ``m`` (called at the start of each solve and at every refresh). Its
    entries must be positive; its stability is the caller's responsibility.

Mass scale (``options.mass_scale``)
-----------------------------------
``"bound"``    the masses above as they are: stable by a norm bound, whatever the spectrum.
``"lanczos"``  after each assembly of a tangent-based mass M₀ (Gershgorin, or the bare blocks
    B for "block"), ``lanczos_steps`` Lanczos steps on M₀⁻¹K (self-adjoint in the M₀ inner
    product; one tangent product each, started from the sign pattern of the residual: rough,
    zero on Dirichlet rows, the same on any partition) estimate θ ≈ λ_max(M₀⁻¹K) from below,
    and the mass becomes M = c M₀ with c = safety · (Δt²/4) · θ, so that λ_max(M⁻¹K)Δt² ≈
    4/safety: the heaviest stable mass becomes the lightest one, and the slow modes, whose
    ω₀Δt sets the iteration count, speed up by 1/√c. For "gershgorin" c ≤ 1 (never heavier
    than the rigorous mass). Ritz values converge to λ_max from below, and fast for the top of
    the spectrum; the safety factor covers the small remaining gap, and the on-growth rule (a)
    below catches what it does not: when it fires, the Rayleigh quotient ω² it saw times the
    current c is a lower bound of λ_max(M₀⁻¹K), and c never drops below the c that puts it at
    the bound again. ``mass_scale = "lanczos"`` with mass="cfl" is rejected.

The mass is (re)computed at the start of every ``solve`` (the stiffness changes between load
steps; ``mass_per_solve = false`` keeps the previous solve's mass instead and relies on the
refresh rules) and, within a solve, according to ``options.mass_refresh``:

``"never"``      only at the start of the solve;
``"every:N"``    additionally every N iterations;
``"on-growth"``  additionally whenever the stiffness is detected to have grown since the last
    assembly, by either of two signs:
    (a) the Rayleigh quotient exceeds the Gershgorin bound of the last assembly,
        ω₀²Δt² > 4/safety — impossible unless the tangent along Δu has stiffened beyond the
        safety margin (an unstable mode also shows up here: it dominates Δu with λΔt² > 4);
        for mass="cfl" the threshold is the stability limit ω₀²Δt² > 4 itself;
    (b) ‖R‖₂ > refresh_growth · ‖R‖₂ at the last assembly (a damped conservative system
        cannot gain energy, so sustained residual growth means the mass no longer bounds K).

Damping (``options.damping``)
-----------------------------
``"rayleigh"``  viscous damping c = 2ω₀ (critical for the lowest mode), with ω₀ from the
    Oakley–Knight modified Rayleigh quotient of the last step,
        ω₀² = max(Δuᵀ(T_k − T_{k−1}) / (Δuᵀ M Δu), 0),   Δu = u^k − u^{k−1} = Δt v^{k−½},
    re-estimated every iteration; cΔt is clipped to ``damping_limit`` (< 2, so the
    velocity-decay factor (2 − cΔt)/(2 + cΔt) stays positive). As the fast modes die out Δu
    becomes the lowest mode and ω₀ tends to the first eigenfrequency of M⁻¹K.
``"kinetic"``  no viscous damping (c = 0); the kinetic energy ½ vᵀMv of every half-step
    velocity is tracked and when it decreases (a peak was passed at the previous sample) the
    displacement is moved back to the peak, u ← u^n − ½Δt v^{n−½} (Barnes' correction
    u^{n+1} − (3/2)Δt v^{n+½} + ½Δt² M⁻¹R^n, which equals this for the undamped scheme), the
    velocity is zeroed, the residual is re-evaluated there (this counts as an iteration), and
    the integration restarts with v^{½} = (Δt/2) M⁻¹R.

Termination
-----------
Converged when ‖R‖₂ ≤ max(rtol · ‖F‖₂, atol), Euclidean norms over all dofs, with ‖F‖₂
(``force_norm``) supplied by the caller to each solve. Diverged (``converged=False``, reason
starting with "diverged") when ‖R‖₂ is NaN/inf or exceeds ``divergence_factor`` × ‖R⁰‖₂;
``"max_iterations"`` when the limit is hit. On every failure ``u`` is restored to its value at
entry (the caller's last converged state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Union

import numpy as np

from mpi4py import MPI
from petsc4py import PETSc

from ...errors import InputError
from .block_layout import BlockLayout, check_block_ids
from .options import DynamicRelaxationOptions

ResidualFn = Callable[[PETSc.Vec, PETSc.Vec], None]
TangentFn = Callable[[PETSc.Vec, PETSc.Mat], None]
MassFn = Callable[[PETSc.Vec, PETSc.Vec], None]
MonitorFn = Callable[[int, float, float, float], None]



class NonFiniteTangent(ArithmeticError):
    """The tangent (for the mass) holds NaN/Inf; raised collectively, ends the solve."""


@dataclass
class DRResult:
    """Outcome of one :meth:`DynamicRelaxation.solve`.

    reason: "converged" | "max_iterations" | "diverged: ..." (non-finite or growing residual).
    iterations: residual evaluations after the initial one (= displacement updates, kinetic
        resets included). residual_history[i] = ‖R‖₂ after i iterations (length iterations+1).
    kinetic_energy_history: ½ vᵀMv of each half-step velocity computed.
    omega_history: ω₀ = sqrt of the Rayleigh quotient after each iteration that had one (both
        damping modes; for "kinetic" it is diagnostic only).
    mass_assemblies: mass computations in this solve (the initial one included).
    kinetic_resets: velocity resets at kinetic-energy peaks.
    mass_scale: the factor c ≤ 1 of mass_scale="lanczos" at the last assembly (1 otherwise).
    """

    converged: bool
    reason: str
    iterations: int
    residual_norm: float
    residual_history: list = field(default_factory=list)
    kinetic_energy_history: list = field(default_factory=list)
    omega_history: list = field(default_factory=list)
    mass_assemblies: int = 0
    kinetic_resets: int = 0
    mass_scale: float = 1.0

    @property
    def omega(self) -> float:
        """The last Rayleigh-quotient estimate of the first eigenfrequency (nan if none)."""
        return self.omega_history[-1] if self.omega_history else float("nan")


class DynamicRelaxation:
    """Dynamic-relaxation solver on PETSc vectors (see the module docstring).

    residual(u, r)   fills r = T(u) − F (Dirichlet rows 0).
    tangent(u, K)    assembles ∂T/∂u into ``tangent_matrix``; needed for mass="gershgorin".
    options          :class:`DynamicRelaxationOptions`.
    comm             the communicator of the vectors (an mpi4py or PETSc communicator).
    cfl_mass         for mass="cfl": a Vec of positive lumped masses, or ``cfl_mass(u, m)``.
    monitor          optional ``monitor(iteration, residual_norm, kinetic_energy, omega)``,
                     called after every residual evaluation (collectively, on all ranks).
    tangent_matrix   the caller's (preallocated AIJ/BAIJ) Mat that ``tangent`` fills.
    mass_blocks      for mass="block": integer array, the global block id (≥ 0) of every local
                     (owned) dof; dofs with one id form one block, on whatever ranks they are.
    """

    def __init__(
        self,
        residual: ResidualFn,
        tangent: Optional[TangentFn],
        options: DynamicRelaxationOptions,
        comm,
        cfl_mass: Union[PETSc.Vec, MassFn, None] = None,
        monitor: Optional[MonitorFn] = None,
        tangent_matrix: Optional[PETSc.Mat] = None,
        mass_blocks: Optional[np.ndarray] = None,
    ):
        if not isinstance(options, DynamicRelaxationOptions):
            raise InputError("options", "a DynamicRelaxationOptions")
        if options.mass in ("gershgorin", "block"):
            if tangent is None or tangent_matrix is None:
                raise InputError("tangent", f'mass="{options.mass}" needs tangent and tangent_matrix')
            if options.mass == "block" and mass_blocks is None:
                raise InputError("mass_blocks", 'mass="block" needs a block id per local dof')
        elif cfl_mass is None:
            raise InputError("cfl_mass", 'mass="cfl" needs a Vec or a callable cfl_mass(u, m)')
        self.residual = residual
        self.tangent = tangent
        self.options = options
        self.comm = comm
        self.cfl_mass = cfl_mass
        self.monitor = monitor
        self.K = tangent_matrix
        self.mass: Optional[PETSc.Vec] = None  # the fictitious lumped mass of the last solve
        self._inv_mass: Optional[PETSc.Vec] = None
        self._block_ids = None if mass_blocks is None else check_block_ids(mass_blocks)
        self._blocks = None  # the BlockLayout, built at the first assembly (needs the layout)
        self._block_mass = None  # (M, M⁻¹) as block-diagonal PETSc Mats, for mass="block"
        self._scale = 1.0        # mass_scale="lanczos": the factor c of the last assembly
        self._scale_floor = 0.0  # ... and a lower bound for it learnt from instabilities
        self._mass_ready = False  # a complete mass from an earlier solve exists

    # -- mass ------------------------------------------------------------------------------
    def _tangent_csr(self, u: PETSc.Vec):
        """The tangent at u as local CSR arrays; NonFiniteTangent on every rank if any rank's
        has a NaN/Inf (a collapsed element: the mass cannot be built, the solve has failed)."""
        K = self.K
        K.zeroEntries()
        self.tangent(u, K)
        K.assemble()
        ai, aj, av = K.getValuesCSR()
        comm = K.getComm().tompi4py()
        if comm.allreduce(not bool(np.isfinite(av).all()), op=MPI.LOR):
            raise NonFiniteTangent("tangent is not finite")
        return ai, aj, av

    def _assemble_mass(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """The mass at u; r = residual at u (the start of the Lanczos estimate)."""
        self._mass_ready = False
        self._assemble_mass_now(u, r)
        self._mass_ready = True

    def _assemble_mass_now(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        o = self.options
        lanczos = o.mass_scale == "lanczos" and o.mass != "cfl"
        self._assemble_rigorous_mass(u, bound=not lanczos)
        self._scale = 1.0
        if not lanczos:
            return
        lam = self._lanczos_lambda_max(r)
        if lam is None or not lam > 0:  # e.g. r = 0: keep (or make) the rigorous mass
            if o.mass == "block":
                self._assemble_rigorous_mass(u, bound=True)
            return
        c = max(o.safety * o.time_step**2 / 4.0 * lam, self._scale_floor)
        if o.mass == "gershgorin":
            c = min(c, 1.0)  # the Gershgorin mass is rigorous: never heavier than it
        if c != 1.0:
            self._scale = c
            if self._block_mass is not None:
                self._block_mass[0].scale(c)
                self._block_mass[1].scale(1.0 / c)
            else:
                self._inv_mass.scale(1.0 / c)
            self.mass.scale(c)

    def _lanczos_lambda_max(self, r: PETSc.Vec) -> Optional[float]:
        """Largest Ritz value of M⁻¹K (self-adjoint in the M inner product) after
        ``lanczos_steps`` Lanczos steps, K the tangent just assembled. The start vector is the
        sign pattern of the residual: zero on the Dirichlet rows (so their trivial modes stay
        out), rough (so the stiff modes are in it) and independent of the partition."""
        q = r.duplicate()
        q.setArray(np.sign(r.getArray(readonly=True)))
        q_prev, z, y, mz = q.duplicate(), q.duplicate(), q.duplicate(), q.duplicate()
        try:
            self._mass_times(q, mz)
            b0 = q.dot(mz)
            if not b0 > 0:
                return None
            q.scale(1.0 / math.sqrt(b0))
            alphas, betas = [], []
            beta = 0.0
            for j in range(self.options.lanczos_steps):
                self.K.mult(q, z)
                alpha = q.dot(z)
                self._inverse_mass_times(z, y)
                y.axpy(-alpha, q)
                if j:
                    y.axpy(-beta, q_prev)
                self._mass_times(y, mz)
                alphas.append(alpha)
                beta = math.sqrt(max(y.dot(mz), 0.0))
                if not math.isfinite(beta) or beta <= 1e-12 * abs(alpha):
                    break
                betas.append(beta)
                q_prev, q = q, q_prev
                y.copy(q)
                q.scale(1.0 / beta)
            n = len(alphas)
            T = np.diag(alphas) + np.diag(betas[: n - 1], 1) + np.diag(betas[: n - 1], -1)
            lam = float(np.linalg.eigvalsh(T)[-1])
            return lam if math.isfinite(lam) else None
        finally:
            for x in (q, q_prev, z, y, mz):
                x.destroy()

    def _assemble_rigorous_mass(self, u: PETSc.Vec, bound: bool = True) -> None:
        """The mass of the rule; for "block" with bound=False the bare blocks (M = B)."""
        o = self.options
        m = self.mass
        if o.mass == "block":
            K = self.K
            ai, aj, av = self._tangent_csr(u)
            if len(ai) - 1 != m.getLocalSize() or len(self._block_ids) != m.getLocalSize():
                raise InputError("mass_blocks", "one block id per local dof of the vectors")
            if self._blocks is None or self._blocks.n != m.getLocalSize():
                self._blocks = BlockLayout(self._block_ids, m.getComm().tompi4py(),
                                            m.getOwnershipRange()[0])
            self._destroy_block_mass()
            Bmat, Binv = self._blocks.matrices(ai, aj, av, m)
            scale = 1.0  # M = B, scaled by the Lanczos estimate in _assemble_mass
            if bound:  # s = safety (Δt²/4) ‖B⁻¹K‖_∞
                C = Binv.matMult(K)
                ci, _, cv = C.getValuesCSR()
                rows = np.repeat(np.arange(len(ci) - 1), np.diff(ci))
                sums = np.bincount(rows, weights=np.abs(cv), minlength=len(ci) - 1)
                C.destroy()
                norm = m.getComm().tompi4py().allreduce(float(sums.max()) if len(sums) else 0.0,
                                                        op=MPI.MAX)
                scale = o.safety * o.time_step**2 / 4.0 * (norm if norm > 0 else 1.0)
                Bmat.scale(scale)
                Binv.scale(1.0 / scale)
            self._block_mass = (Bmat, Binv)
            Bmat.getDiagonal(m)
            self._inv_mass.set(0.0)  # not used: M⁻¹ is applied by blocks
            return
        if o.mass == "gershgorin":
            ai, _, av = self._tangent_csr(u)
            nloc = len(ai) - 1
            if nloc != m.getLocalSize():
                raise InputError("tangent_matrix", "row layout equal to the vector layout")
            counts = np.diff(ai)
            rows = np.repeat(np.arange(nloc), counts)
            sums = np.bincount(rows, weights=np.abs(av), minlength=nloc)
            scale = o.safety * o.time_step**2 / 4.0
            arr = scale * sums
            m.setArray(arr)
            mmax = m.max()[1]  # collective: every rank calls it
            zero = sums <= 0.0
            if zero.any():
                arr[zero] = mmax if mmax > 0 else 1.0
                m.setArray(arr)
        else:
            if callable(self.cfl_mass) and not isinstance(self.cfl_mass, PETSc.Vec):
                self.cfl_mass(u, m)
            else:
                self.cfl_mass.copy(m)
            if not m.min()[1] > 0:
                raise InputError("cfl_mass", "entries > 0")
        self._inv_mass.set(1.0)
        self._inv_mass.pointwiseDivide(self._inv_mass, m)

    def _inverse_mass_times(self, r: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = M⁻¹ r."""
        if self._block_mass is None:
            out.pointwiseMult(self._inv_mass, r)
        else:
            self._block_mass[1].mult(r, out)

    def _mass_times(self, x: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = M x."""
        if self._block_mass is None:
            out.pointwiseMult(self.mass, x)
        else:
            self._block_mass[0].mult(x, out)

    def _destroy_block_mass(self) -> None:
        if self._block_mass is not None:
            for mat in self._block_mass:
                mat.destroy()
            self._block_mass = None

    def close(self) -> None:
        """Destroy the mass vectors and matrices (the caller's tangent matrix stays theirs)."""
        self._destroy_block_mass()
        for vec in (self.mass, self._inv_mass):
            if vec is not None:
                vec.destroy()
        self.mass = self._inv_mass = None
        self._mass_ready = False

    # -- solve -----------------------------------------------------------------------------
    def solve(self, u: PETSc.Vec, force_norm: float) -> DRResult:
        """Relax from ``u`` (updated in place) to ‖R‖₂ ≤ max(rtol·force_norm, atol).

        ``force_norm`` is ‖F‖₂ of the current load. On failure ``u`` is restored.
        """
        if not (isinstance(force_norm, (int, float, np.floating)) and math.isfinite(force_norm)
                and force_norm >= 0):
            raise InputError("force_norm", "a finite number >= 0")
        o = self.options
        dt = o.time_step
        tol = max(o.rtol * float(force_norm), o.atol)
        interval = o.refresh_interval
        on_growth = o.mass_refresh == "on-growth"
        kinetic = o.damping == "kinetic"
        # rule (a): the Gershgorin bound on ω²Δt² at the last assembly; for a caller's CFL mass
        # there is no bound, so only the stability limit itself (4) is used.
        bound = 4.0 / o.safety if o.mass in ("gershgorin", "block") else 4.0

        reuse = not o.mass_per_solve and self._mass_ready
        if self.mass is None or self.mass.getSizes() != u.getSizes():
            self.mass = u.duplicate()
            self._inv_mass = u.duplicate()
            self._destroy_block_mass()
            reuse = False
        u_entry = u.copy()
        r = u.duplicate()        # residual T − F at the current u
        r_prev = u.duplicate()   # residual of the previous iterate
        acc = u.duplicate()      # M⁻¹R = −M⁻¹ r
        v = u.duplicate()        # v^{n−½}
        v_new = u.duplicate()    # v^{n+½}
        work = u.duplicate()

        def kinetic_energy(x: PETSc.Vec) -> float:
            self._mass_times(x, work)
            return 0.5 * x.dot(work)

        it, assemblies, resets, rnorm = 0, 0, 0, float("nan")
        res_hist: list = []
        ke_hist: list = []
        om_hist: list = []
        try:
            self.residual(u, r)
            rnorm = r.norm()
            res_hist.append(rnorm)
            if not reuse:
                self._assemble_mass(u, r)
                assemblies = 1
            r0 = rnorm
            r_ref = rnorm
            omega = float("nan")
            ke = 0.0
            restart = True
            reason = None
            best, best_it = rnorm, 0
            rate_window = max(1000, o.stagnation_iterations // 5)
            rate_it, rate_best = 0, rnorm
            if self.monitor is not None:
                self.monitor(it, rnorm, ke, omega)

            while True:
                if not math.isfinite(rnorm):
                    reason = "diverged: residual norm is not finite"
                    break
                if rnorm > o.divergence_factor * r0:
                    reason = f"diverged: residual norm grew by more than {o.divergence_factor:g}x"
                    break
                if rnorm <= tol:
                    reason = "converged"
                    break
                if it >= o.max_iterations:
                    reason = "max_iterations"
                    break
                if rnorm < 0.9 * best:
                    best, best_it = rnorm, it
                elif it - best_it >= o.stagnation_iterations:
                    reason = (f"stagnated: ||R|| fell by less than 10 % in "
                              f"{o.stagnation_iterations} iterations")
                    break
                if it - rate_it >= rate_window:
                    needed = _iterations_needed(rate_best, min(best, rnorm), it - rate_it, tol)
                    if it + needed > o.max_iterations:
                        reason = (f"converging too slowly: ~{needed:.3g} more iterations needed "
                                  f"at the rate of the last {it - rate_it} (max_iterations {o.max_iterations})")
                        break
                    rate_it, rate_best = it, min(best, rnorm)

                self._inverse_mass_times(r, acc)
                acc.scale(-1.0)
                if restart:
                    # v^{½} = (Δt/2) M⁻¹R: a start from rest at the current u.
                    v.set(0.0)
                    v.axpy(0.5 * dt, acc)
                    ke = kinetic_energy(v)
                    ke_hist.append(ke)
                    restart = False
                else:
                    # Oakley–Knight modified Rayleigh quotient, Δu = Δt v^{n−½}.
                    work.waxpy(-1.0, r_prev, r)
                    num = dt * v.dot(work)
                    den = 2.0 * dt * dt * ke  # Δuᵀ M Δu = Δt² vᵀMv
                    if den > 0.0 and math.isfinite(num):
                        omega = math.sqrt(max(num / den, 0.0))
                        om_hist.append(omega)
                        if on_growth and (omega * dt) ** 2 > bound:
                            # the mass no longer bounds the stiffness along Δu: ω²·c is a lower
                            # bound of λ_max(M_rigorous⁻¹K), keep the next scale above it
                            self._scale_floor = max(
                                self._scale_floor, self._scale * (omega * dt) ** 2 * o.safety / 4.0)
                            self._assemble_mass(u, r)
                            assemblies += 1
                            r_ref = rnorm
                            self._inverse_mass_times(r, acc)
                            acc.scale(-1.0)
                    if kinetic:
                        v_new.waxpy(dt, acc, v)
                        ke_new = kinetic_energy(v_new)
                        ke_hist.append(ke_new)
                        if ke_new < ke:
                            # Peak at t^{n−½}: u_peak = u^n − ½Δt v^{n−½}; restart from rest there.
                            u.axpy(-0.5 * dt, v)
                            resets += 1
                            restart = True
                            r, r_prev = r_prev, r
                            it += 1
                            self.residual(u, r)
                            rnorm = r.norm()
                            res_hist.append(rnorm)
                            if self.monitor is not None:
                                self.monitor(it, rnorm, 0.0, omega)
                            continue
                        v, v_new = v_new, v
                        ke = ke_new
                    else:
                        cdt = 2.0 * omega * dt if math.isfinite(omega) else 0.0
                        cdt = min(cdt, o.damping_limit)
                        v.axpby(2.0 * dt / (2.0 + cdt), (2.0 - cdt) / (2.0 + cdt), acc)
                        ke = kinetic_energy(v)
                        ke_hist.append(ke)

                u.axpy(dt, v)
                r, r_prev = r_prev, r
                it += 1
                self.residual(u, r)
                rnorm = r.norm()
                res_hist.append(rnorm)
                if self.monitor is not None:
                    self.monitor(it, rnorm, ke, omega)

                refresh = False
                if interval is not None and it % interval == 0:
                    refresh = True
                elif on_growth and rnorm > o.refresh_growth * r_ref:
                    refresh = True
                if not math.isfinite(rnorm) or rnorm <= tol:
                    refresh = False  # diverged or converged: stop at the top of the loop
                if refresh:
                    self._assemble_mass(u, r)
                    assemblies += 1
                    r_ref = rnorm
                    ke = kinetic_energy(v)  # KE of v^{n−½} in the new mass (Rayleigh denominator)

        except NonFiniteTangent as err:  # collective: every rank got here
            reason = f"diverged: {err} (no mass can be built from it)"
        except BaseException:
            u_entry.copy(u)  # a callback raised: give the caller its state back
            raise

        converged = reason == "converged"
        if not converged:
            u_entry.copy(u)
            self._mass_ready = False  # mass_per_solve=false: do not retry with a suspect mass
        for x in (u_entry, r, r_prev, acc, v, v_new, work):
            x.destroy()
        return DRResult(
            converged=converged,
            reason=reason,
            iterations=it,
            residual_norm=rnorm,
            residual_history=res_hist,
            kinetic_energy_history=ke_hist,
            omega_history=om_hist,
            mass_assemblies=assemblies,
            kinetic_resets=resets,
            mass_scale=self._scale,
        )


def _iterations_needed(before: float, now: float, window: int, tol: float) -> float:
    """Iterations to bring ‖R‖ from `now` to `tol` at the geometric rate seen over the last
    `window` iterations (from `before`); 0 when it did not fall (the stagnation test's case)."""
    if not now < before:
        return 0.0
    return math.log(now / tol) / (math.log(before / now) / window) if now > tol else 0.0


