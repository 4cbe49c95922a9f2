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

Fictitious mass
---------------
``options.mass`` ("gershgorin" | "block" | "cfl" | "multigrid" | "two-grid") and ``options.mass_scale``
("bound" | "lanczos") choose M; the rules, and why each keeps the scheme stable, are in
`mass.py` (:class:`FictitiousMass`, which owns M and M⁻¹) and, for the preconditioner as the
mass, `multigrid_mass.py` (:class:`MultigridMass`: M⁻¹ is a V-cycle, M itself is never formed).

Momentum. The solver carries p = M v beside v, updated by the same recurrence with R in
place of M⁻¹R (p^{n+½} = [(2 − cΔt) p^{n−½} + 2Δt R^n] / (2 + cΔt)), so kinetic energies are
½ vᵀp and no product with M is needed. After a new mass p is re-formed as M v, or, where M
cannot be formed (the V-cycle mass), the integration restarts from rest.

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
``"spectral"``  the same c = 2ω₀, but ω₀² the lowest Ritz value of the Lanczos estimate
    that scaled the mass (``mass_scale = "lanczos"``), fixed until the next mass. Where
    κ(M⁻¹K) is small (the V-cycle mass: ~20) the fast and slow modes die out at similar
    rates, Δu never becomes the lowest mode and the Rayleigh quotient sees the top of the
    spectrum (ω₀Δt ≈ 1.8 on the cornea): it then over-damps the slow modes, and this does not.
With the V-cycle masses ("multigrid", "two-grid") both viscous dampings take, in a solve's
tail (‖R‖₂ < 0.1 ‖R⁰‖₂ and the Rayleigh ω₀ steady), the c that critically damps ω₀ in the
discrete recurrence instead of c = 2ω₀: cΔt = ω₀Δt √(4 − ω₀²Δt²) for β = 0 (`critical_damping.py`).
``"kinetic"``  no viscous damping (c = 0); the kinetic energy ½ vᵀMv of every half-step
    velocity is tracked and when it decreases (a peak was passed at the previous sample) the
    displacement is moved back to the peak, u ← u^n − ½Δt v^{n−½} (Barnes' correction
    u^{n+1} − (3/2)Δt v^{n+½} + ½Δt² M⁻¹R^n, which equals this for the undamped scheme), the
    velocity is zeroed, the residual is re-evaluated there (this counts as an iteration), and
    the integration restarts with v^{½} = (Δt/2) M⁻¹R.

Stiffness-proportional damping (``options.stiffness_damping`` β)
----------------------------------------------------------------
The force of both recurrences is R^n − β(T^n − T^{n−1}) (a damping force βΔt K v, lagged and
matrix-free); why, its stability limit and the automatic β: `stiffness_damping.py`.

Steps taken back
----------------
An iteration that raises ‖R‖₂ more than ``JUMP_FACTOR``-fold (or to non-finite) is a step too
long for the stiffness it ran into: a mass built on slack collagen lets the first steps stretch
fibrils into their exponential stiffening. u and its residual return to the last iterate, the
mass is made ``SLOW_DOWN`` times heavier and the integration goes on from rest; once ‖R‖₂ is
below ``RECOVERED`` times its pre-jump value the mass is rebuilt at the state reached. At most
``MAX_TAKE_BACKS`` per solve, only for a mass scalable in place (the V-cycle's); the evaluation
counts as an iteration. Measured: docs/dynamic-relaxation.md, "Steps taken back".

Step length
-----------
Two guards where the collagen stiffens exponentially (`step_length.py`): a step that would
change some truss's stretch by more than ``strain_limit`` is shortened (v and p scaled down:
energy removed, never added), and a mass made heavier by rule (a) is built again at the state
reached once ‖R‖₂ has fallen ``SETTLED``-fold since (the heavier mass would slow the tail).

Termination
-----------
Converged when ‖R‖₂ ≤ max(rtol · ‖F‖₂, atol), Euclidean norms over all dofs, with ‖F‖₂
(``force_norm``) supplied by the caller to each solve. Diverged (``converged=False``, reason
starting with "diverged") when ‖R‖₂ is NaN/inf or exceeds ``divergence_factor`` × ‖R⁰‖₂;
``"max_iterations"`` when the limit is hit; "stagnated: ..." and "converging too slowly: ..."
earlier, when it is clear that it would be (``stagnation_iterations``, options.py). On every
failure ``u`` is restored to its value at entry (the caller's last converged state).
"""

from __future__ import annotations

import math
from typing import Callable, Optional, Union

import numpy as np

from petsc4py import PETSc

from ...errors import InputError
from .critical_damping import TAIL as DAMPING_TAIL, steady, viscous_damping
from .exits import exit_reason
from .mass import FictitiousMass, MassFn, NonFiniteTangent, TangentFn  # noqa: F401 (re-export)
from .multigrid_mass import MultigridMass
from .two_grid_mass import TwoGridMass
from .options import CYCLE_MASSES, DynamicRelaxationOptions
from .state import DRResult, SolveState
from .step_length import LimitedFractionFn, limit_step, note_stiffening, settled
from .stiffness_damping import BETA_WINDOW, TAIL, overdamped

# steps taken back (module docstring): a jump no stable transient makes (the first steps from
# rest raise ||R|| ~5x), a heavier mass that halves the step's reach until ||R|| has fallen
# below half its value before the jump, and a limit per solve
JUMP_FACTOR = 100.0
SLOW_DOWN = 4.0
RECOVERED = 0.5
MAX_TAKE_BACKS = 3

ResidualFn = Callable[[PETSc.Vec, PETSc.Vec], None]
MonitorFn = Callable[[int, float, float, float], None]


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
    near_nullspace   for mass="multigrid": the rigid-body modes (a PETSc NullSpace) for GAMG.
    region_dofs      for mass="multigrid": the global indices of this rank's dofs of a soft
                     region the V-cycle solves exactly (`damaged_region_solve`), or None.
    two_grid         for mass="two-grid": the coarse level (`two_grid_mass.TwoGridLevels`).
    stretch_limited_fraction  optional ``f(u, du, limit)``: α ≤ 1 such that u + α du changes no
                     truss's stretch by more than limit (collective), for ``options.strain_limit``.
    """

    def __init__(self, residual: ResidualFn, tangent: Optional[TangentFn],
                 options: DynamicRelaxationOptions, comm,
                 cfl_mass: Union[PETSc.Vec, MassFn, None] = None,
                 monitor: Optional[MonitorFn] = None,
                 tangent_matrix: Optional[PETSc.Mat] = None,
                 mass_blocks: Optional[np.ndarray] = None,
                 near_nullspace: Optional[PETSc.NullSpace] = None,
                 region_dofs: Optional[np.ndarray] = None, two_grid=None,
                 stretch_limited_fraction: Optional[LimitedFractionFn] = None):
        if not isinstance(options, DynamicRelaxationOptions):
            raise InputError("options", "a DynamicRelaxationOptions")
        if options.mass == "multigrid":
            if tangent is None or tangent_matrix is None:
                raise InputError("tangent", 'mass="multigrid" needs tangent and tangent_matrix')
            self._mass = MultigridMass(options, tangent, tangent_matrix, near_nullspace, region_dofs)
        elif options.mass == "two-grid":
            if two_grid is None:
                raise InputError("two_grid", 'mass="two-grid" needs its coarse level (TwoGridLevels)')
            self._mass = TwoGridMass(options, two_grid)
        else:
            self._mass = FictitiousMass(options, tangent, tangent_matrix, cfl_mass, mass_blocks)
        self.residual, self.tangent, self.options, self.comm = residual, tangent, options, comm
        self.cfl_mass, self.monitor, self.K = cfl_mass, monitor, tangent_matrix
        self.stretch_limited_fraction = stretch_limited_fraction
        # the cycle masses' tails: the discrete critical damping; the paper's: c = 2ω₀ (MODEL.md §6)
        self._discrete_damping = options.mass in CYCLE_MASSES
        # β in force: from the start, or (automatic) once a solve shows over-damping
        self._beta = 0.0 if options.stiffness_damping_auto else options.stiffness_damping_ratio

    @property
    def mass(self) -> Optional[PETSc.Vec]:
        """The diagonal of the fictitious mass of the last solve (None before the first)."""
        return self._mass.diag

    @property
    def fictitious_mass(self) -> Union[FictitiousMass, MultigridMass]:
        """The mass object (its `block`: (M, M⁻¹) for mass="block"; `blocks`: its BlockLayout)."""
        return self._mass

    def close(self) -> None:
        """Destroy the mass vectors and matrices (the caller's tangent matrix stays theirs)."""
        self._mass.close()

    # -- solve -----------------------------------------------------------------------------
    def solve(self, u: PETSc.Vec, force_norm: float) -> DRResult:
        """Relax from ``u`` (updated in place) to ‖R‖₂ ≤ max(rtol·force_norm, atol).

        ``force_norm`` is ‖F‖₂ of the current load. On failure ``u`` is restored.
        """
        if not (isinstance(force_norm, (int, float, np.floating)) and math.isfinite(force_norm)
                and force_norm >= 0):
            raise InputError("force_norm", "a finite number >= 0")
        reuse = self._mass.fit(u) and not self.options.mass_per_solve and self._mass.ready
        s = self._new_state(u, force_norm)
        try:
            return self._finish(s, self._relax(s, reuse))
        except BaseException:
            s.u_entry.copy(u)  # a callback raised: give the caller its state back
            raise
        finally:
            s.destroy()

    def _new_state(self, u: PETSc.Vec, force_norm: float) -> SolveState:
        """The loop state: the settings the options imply for this solve, fresh work vectors."""
        o = self.options
        return SolveState(
            u=u, dt=o.time_step, tol=max(o.rtol * float(force_norm), o.atol),
            interval=o.refresh_interval, on_growth=o.mass_refresh == "on-growth",
            kinetic=o.damping == "kinetic", spectral=o.damping == "spectral",
            beta=self._beta, bound=self._mass.stability_bound,
            rate_window=max(1000, o.stagnation_iterations // 5))

    def _relax(self, s: SolveState, reuse: bool) -> str:
        """Iterate from u to an exit; its reason."""
        try:
            self._start(s, reuse)
            while (reason := exit_reason(s, self.options)) is None:
                self._step(s)
            return reason
        except NonFiniteTangent as err:  # collective: every rank got here
            return f"diverged: {err} (no mass can be built from it)"

    def _start(self, s: SolveState, reuse: bool) -> None:
        """The initial residual, the mass (unless the last solve's is reused), the references."""
        self.residual(s.u, s.r)
        s.rnorm = s.r.norm()
        s.res_hist.append(s.rnorm)
        if not reuse:
            self._mass.assemble_for_solve(s.u, s.r)
            s.assemblies = 1
        s.r0 = s.r_ref = s.best = s.rate_best = s.rnorm
        if self.monitor is not None:
            self.monitor(s.it, s.rnorm, s.ke, s.omega)

    def _finish(self, s: SolveState, reason: str) -> DRResult:
        """Restore u on failure; the result."""
        converged = reason == "converged"
        if not converged:
            s.u_entry.copy(s.u)
            self._mass.ready = False  # mass_per_solve=false: do not retry with a suspect mass
        return DRResult(converged=converged, reason=reason, iterations=s.it, residual_norm=s.rnorm,
                        residual_history=s.res_hist, kinetic_energy_history=s.ke_hist,
                        omega_history=s.om_hist, mass_assemblies=s.assemblies,
                        kinetic_resets=s.resets, take_backs=s.take_backs, mass_scale=self._mass.scale,
                        stiffness_damping=s.beta, limited_steps=s.limited)

    # -- one iteration ---------------------------------------------------------------------
    def _step(self, s: SolveState) -> None:
        """v^{n+½}, then u^{n+1} = u^n + Δt v^{n+½}, its residual and the refresh rules — unless
        a kinetic reset moved u back to the energy peak instead (itself an iteration)."""
        self._acceleration(s)
        if not s.restart:
            self._rayleigh_quotient(s)  # rule (a) may need a new mass, and so a restart
        if s.restart:
            self._start_from_rest(s)
        elif s.kinetic:
            if self._kinetic_step(s):
                return
        else:
            self._damped_step(s)
        limit_step(s, self.stretch_limited_fraction, self.options.step_strain_limit)
        s.u.axpy(s.dt, s.v)
        before = s.rnorm  # ‖R‖₂ where the step started (after a take-back: not res_hist[-1])
        self._evaluate(s, s.ke)
        if self._jumped(s, before) and self._mass.slow_down(SLOW_DOWN):
            self._take_back(s, before)
            return
        if s.beta == 0.0 and self.options.stiffness_damping_auto and s.it % BETA_WINDOW == 0:
            self._switch_on_stiffness_damping(s)
        if self._recovered(s) or settled(s) or self._refresh_due(s):
            self._reassemble_mass(s)

    def _jumped(self, s: SolveState, before: float) -> bool:
        """The last iteration raised ‖R‖₂ from `before` JUMP_FACTOR-fold or made it non-finite
        (and this solve may still take a step back)."""
        return s.take_backs < MAX_TAKE_BACKS and not s.rnorm <= JUMP_FACTOR * before

    def _take_back(self, s: SolveState, before: float) -> None:
        """u^{n+1} → u^n with its residual (norm `before`); the next step starts from rest (in
        the heavier mass the caller made)."""
        s.take_backs += 1
        s.u.axpy(-s.dt, s.v)
        s.r, s.r_prev = s.r_prev, s.r
        s.rnorm = before
        s.restart = True
        s.recover_below = RECOVERED * before

    def _recovered(self, s: SolveState) -> bool:
        """The mass is still slowed down (a step taken back, no assembly since) and ‖R‖₂ has
        fallen below RECOVERED times its value before the jump: time for a mass of the state
        reached."""
        return self._mass.slowdown > 1.0 and s.rnorm <= s.recover_below

    def _switch_on_stiffness_damping(self, s: SolveState) -> None:
        """The automatic β (`stiffness_damping.py`): on once the last window shows the slow
        modes over-damped, in the tail (‖R‖ < TAIL ‖R⁰‖) and a full window after the last
        change of mass or start from rest (a transient is no mode's decay). The mass is made
        heavier by the factor β needs, for this solve and the next ones (the momentum scales
        with it)."""
        if s.it - s.settled_since < BETA_WINDOW or not s.rnorm < TAIL * s.r0:
            return  # the window is no steady decay in one mass (yet)
        if not overdamped(s.res_hist, s.om_hist, s.dt):
            return
        factor = self.options.damped_stability_factor / self.options.stability_factor
        self._mass.make_heavier(factor)
        s.p.scale(factor)
        s.ke *= factor
        s.beta = self._beta = self.options.stiffness_damping_ratio
        s.bound = self._mass.stability_bound

    def _acceleration(self, s: SolveState) -> None:
        """acc = M⁻¹R = −M⁻¹ f, f = r + β(r − r_prev) the force of this step (r after a start
        from rest, when there is no previous residual of the motion)."""
        if s.beta > 0.0 and not s.restart:
            s.work_force.waxpy(-1.0, s.r_prev, s.r)
            s.work_force.aypx(s.beta, s.r)
            s.force = s.work_force
        else:
            s.force = s.r  # the residual itself, not a copy
        self._mass.apply_inverse(s.force, s.acc)
        s.acc.scale(-1.0)

    def _start_from_rest(self, s: SolveState) -> None:
        """v^{½} = (Δt/2) M⁻¹R: a start from rest at the current u."""
        s.settled_since = s.it  # a new transient: the over-damping test waits a window
        s.v.set(0.0)
        s.v.axpy(0.5 * s.dt, s.acc)
        s.p.set(0.0)
        s.p.axpy(-0.5 * s.dt, s.r)  # R = −r
        s.set_kinetic_energy()
        s.ke_hist.append(s.ke)
        s.restart = False

    def _rayleigh_quotient(self, s: SolveState) -> None:
        """ω₀ from the Oakley–Knight modified Rayleigh quotient, Δu = Δt v^{n−½}; then
        on-growth rule (a)."""
        dt = s.dt
        s.work.waxpy(-1.0, s.r_prev, s.r)
        num = dt * s.v.dot(s.work)
        den = 2.0 * dt * dt * s.ke  # Δuᵀ M Δu = Δt² vᵀMv
        if not (den > 0.0 and math.isfinite(num)):
            return
        s.omega = math.sqrt(max(num / den, 0.0))
        s.om_hist.append(s.omega)
        if s.on_growth and (s.omega * dt) ** 2 > s.bound:
            # the mass no longer bounds the stiffness along Δu: ω²·c is a lower bound of
            # λ_max(M_rigorous⁻¹K), keep the next scale above it; this step needs the new M
            factor = self._mass.stiffen((s.omega * dt) ** 2)
            s.settled_since = s.it
            if factor is not None:  # the same mass, heavier: the momentum scales with it
                note_stiffening(s)
                s.p.scale(factor)
                s.ke *= factor
                s.acc.scale(1.0 / factor)
                return
            self._mass.raise_scale_floor((s.omega * dt) ** 2)
            self._reassemble_mass(s)
            self._acceleration(s)

    def _damped_step(self, s: SolveState) -> None:
        """v^{n+½} with the damping that critically damps ω₀ (c = 2ω₀ in a solve's transient:
        `critical_damping.py`), ω₀ the Rayleigh quotient's (none before the first estimate)
        or, for damping="spectral", the mass's Lanczos estimate."""
        omega = self._mass.lowest_frequency if s.spectral else math.nan
        omega = omega if math.isfinite(omega) else s.omega  # no Ritz value: the Rayleigh ω₀
        in_tail = self._discrete_damping and s.rnorm < DAMPING_TAIL * s.r0 and steady(s.om_hist)
        cdt = viscous_damping(omega * s.dt, s.beta, in_tail) if math.isfinite(omega) else 0.0
        cdt = min(cdt, self.options.damping_limit)
        b, a = 2.0 * s.dt / (2.0 + cdt), (2.0 - cdt) / (2.0 + cdt)
        s.v.axpby(b, a, s.acc)
        s.p.axpby(-b, a, s.force)
        s.set_kinetic_energy()
        s.ke_hist.append(s.ke)

    def _kinetic_step(self, s: SolveState) -> bool:
        """Undamped v^{n+½}. If its kinetic energy fell, the peak was at t^{n−½}: move u back
        there, u_peak = u^n − ½Δt v^{n−½}, evaluate it and restart from rest; True then."""
        s.v_new.waxpy(s.dt, s.acc, s.v)
        s.p_new.waxpy(-s.dt, s.force, s.p)
        ke_new = 0.5 * s.v_new.dot(s.p_new)
        s.ke_hist.append(ke_new)
        if ke_new < s.ke:
            s.u.axpy(-0.5 * s.dt, s.v)
            s.resets += 1
            s.restart = True
            self._evaluate(s, 0.0)
            return True
        s.v, s.v_new = s.v_new, s.v
        s.p, s.p_new = s.p_new, s.p
        s.ke = ke_new
        return False

    def _evaluate(self, s: SolveState, ke_shown: float) -> None:
        """The residual at the new u: one iteration (the monitor is shown ke_shown)."""
        s.r, s.r_prev = s.r_prev, s.r
        s.it += 1
        self.residual(s.u, s.r)
        s.rnorm = s.r.norm()
        s.res_hist.append(s.rnorm)
        if self.monitor is not None:
            self.monitor(s.it, s.rnorm, ke_shown, s.omega)

    # -- mass refresh ----------------------------------------------------------------------
    def _refresh_due(self, s: SolveState) -> bool:
        """Rule "every:N", or on-growth rule (b), after an iteration."""
        if not math.isfinite(s.rnorm) or s.rnorm <= s.tol:
            return False  # diverged or converged: the loop stops at its next check
        if s.interval is not None and s.it % s.interval == 0:
            return True
        return s.on_growth and s.rnorm > self.options.refresh_growth * s.r_ref

    def _reassemble_mass(self, s: SolveState) -> None:
        """A new mass at the current u; rule (b) measures growth from here."""
        self._mass.assemble(s.u, s.r)
        s.assemblies += 1
        s.r_ref = s.rnorm
        s.stiffened_at = None
        if s.restart or not self._mass.momentum(s.v, s.p):
            s.restart = True  # no momentum in the new mass: go on from rest
        else:
            s.set_kinetic_energy()  # of v^{n−½} in the new mass: the next Rayleigh denominator

