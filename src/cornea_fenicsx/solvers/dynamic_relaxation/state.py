"""The result of one dynamic-relaxation solve and the loop state it is computed in
(`solver.py` has the algorithm)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from petsc4py import PETSc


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
    take_backs: iterations taken back after a jump of ‖R‖ (solver.py, "Steps taken back").
    mass_scale: the factor c ≤ 1 of mass_scale="lanczos" at the last assembly (1 otherwise).
    stiffness_damping: the β in force at the end (the automatic one may have switched it on).
    limited_steps: steps shortened by the strain limit (step_length.py).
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
    take_backs: int = 0
    mass_scale: float = 1.0
    stiffness_damping: float = 0.0
    limited_steps: int = 0

    @property
    def omega(self) -> float:
        """The last Rayleigh-quotient estimate of the first eigenfrequency (nan if none)."""
        return self.omega_history[-1] if self.omega_history else float("nan")


@dataclass
class SolveState:
    """The loop locals of one solve. ``u`` is the caller's Vec (updated in place); the work
    vectors are the solve's own (``destroy()`` them)."""

    # fixed for the solve by the options and force_norm
    u: PETSc.Vec
    dt: float
    tol: float               # converged when ‖R‖₂ ≤ tol
    interval: Optional[int]  # mass_refresh="every:N": N
    on_growth: bool          # mass_refresh="on-growth"
    kinetic: bool            # damping="kinetic"
    spectral: bool           # damping="spectral"
    beta: float              # the stiffness damping β in force
    bound: float             # rule (a): refresh when ω₀²Δt² exceeds it
    rate_window: int         # iterations between two rate tests ("converging too slowly")
    # work vectors
    u_entry: PETSc.Vec = field(init=False)  # u at entry, restored on failure
    r: PETSc.Vec = field(init=False)        # residual T − F at the current u
    r_prev: PETSc.Vec = field(init=False)   # residual of the previous iterate
    acc: PETSc.Vec = field(init=False)      # M⁻¹R = −M⁻¹ r
    v: PETSc.Vec = field(init=False)        # v^{n−½}
    v_new: PETSc.Vec = field(init=False)    # v^{n+½} (kinetic damping)
    p: PETSc.Vec = field(init=False)        # the momentum M v^{n−½}
    p_new: PETSc.Vec = field(init=False)    # M v^{n+½} (kinetic damping)
    work: PETSc.Vec = field(init=False)
    work_force: PETSc.Vec = field(init=False)  # r + β(r − r_prev), where β is on
    force: Optional[PETSc.Vec] = None       # the step's force: work_force, or r itself
    # the iterate
    it: int = 0
    rnorm: float = float("nan")
    omega: float = float("nan")  # the last Rayleigh-quotient ω₀
    ke: float = 0.0              # ½ vᵀMv of v^{n−½}, in the current mass
    restart: bool = True         # next step starts from rest (first step, after a kinetic reset)
    settled_since: int = 0       # iteration of the last start from rest or change of mass
    # reference norms of the exit and refresh tests
    r0: float = float("nan")         # ‖R⁰‖₂ (divergence)
    r_ref: float = float("nan")      # ‖R‖₂ at the last mass assembly (rule (b))
    best: float = float("nan")       # best ‖R‖₂ so far, 10 % steps (stagnation) ...
    best_it: int = 0                 # ... reached at this iteration
    rate_best: float = float("nan")  # best ‖R‖₂ at the last rate test ...
    rate_it: int = 0                 # ... done at this iteration
    # for the DRResult
    assemblies: int = 0
    resets: int = 0
    take_backs: int = 0
    recover_below: float = 0.0       # after a take-back: the ‖R‖₂ that ends its slow-down
    stiffened_at: Optional[float] = None  # ‖R‖₂ at the current mass's first stiffening (rule (a))
    limited: int = 0                 # steps shortened by the strain limit (step_length.py)
    res_hist: list = field(default_factory=list)
    ke_hist: list = field(default_factory=list)
    om_hist: list = field(default_factory=list)

    def __post_init__(self):
        self.u_entry = self.u.copy()
        self.r, self.r_prev, self.acc, self.v, self.v_new, self.p, self.p_new, self.work, self.work_force = (
            self.u.duplicate() for _ in range(9))

    def destroy(self) -> None:
        for x in (self.u_entry, self.r, self.r_prev, self.acc, self.v, self.v_new, self.p,
                  self.p_new, self.work, self.work_force):
            x.destroy()

    def set_kinetic_energy(self) -> None:
        """ke = ½ vᵀM v = ½ vᵀp."""
        self.ke = 0.5 * self.v.dot(self.p)
