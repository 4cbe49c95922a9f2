"""Options of dynamic relaxation (pure Python: validated with the scene, no PETSc needed).
The algorithm they steer is described in `solver.py`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from ...errors import InputError
from ...validation import require, require_bool, require_choice, require_integer, require_number

_MASS = ("gershgorin", "block", "cfl", "multigrid", "two-grid")
# the masses whose M⁻¹ is a multigrid cycle of the tangent (multigrid_mass.py, two_grid_mass.py)
CYCLE_MASSES = ("multigrid", "two-grid")
_DAMPING = ("rayleigh", "kinetic", "spectral")
_MASS_SCALE = ("bound", "lanczos")
# stiffness_damping's value when the scene gives none: for the V-cycle mass, whose close modes
# leave the Rayleigh quotient at the top of the spectrum unless the top is damped (solver.py)
STIFFNESS_DAMPING_MULTIGRID = 0.25
# safety's value when the scene gives none. With β > 0 the modes near the stability limit are
# barely damped (the decay factor tends to 1 there, whatever c), so they need a wider margin:
# on the healthy ramp safety 1.1 took 3.6x the iterations of 1.25-1.4 (docs/dynamic-relaxation.md)
SAFETY, SAFETY_STIFFNESS_DAMPED = 1.1, 1.3
# strain_limit's default for the cycle masses: a fibril's stiffness changes e-fold per ~0.016
# of strain (k2 = 4000), so a step changing a stretch by more than a few of those leaves the
# stiffness the mass was built for; from rest on the keratoconus cone such steps grew ||R||
# 1e139-fold in ten iterations (docs/dynamic-relaxation.md, "Step length")
STRAIN_LIMIT = 0.05


def _quoted(choices) -> str:
    return " | ".join(f'"{c}"' for c in choices)


@dataclass(frozen=True)
class DynamicRelaxationOptions:
    """Options of :class:`DynamicRelaxation` (see the module docstring for the algorithm).

    time_step          fictitious Δt > 0. Dimensionless in effect: both masses scale with Δt²,
                       so the iterates do not depend on it (1 is natural).
    rtol, atol         converged when ‖R‖₂ ≤ max(rtol·‖F‖₂, atol) (Euclidean norms); ≥ 0,
                       not both 0.
    max_iterations     iteration limit (one residual evaluation per iteration), ≥ 1.
    mass               "gershgorin" (from the tangent) | "block" (block-diagonal, from the
                       tangent and the caller's blocks) | "cfl" (caller's lumped mass) |
                       "multigrid" (M⁻¹ a GAMG V-cycle of the tangent: multigrid_mass.py) |
                       "two-grid" (M⁻¹ a two-grid cycle holding no assembled fine tangent:
                       two_grid_mass.py; the caller gives the coarse level).
    damping            "rayleigh" (c = 2ω₀, ω₀ from the Rayleigh quotient of the last step) |
                       "kinetic" (velocity reset at kinetic-energy peaks) | "spectral"
                       (c = 2ω₀, ω₀² the lowest Ritz value of the mass's Lanczos estimate:
                       needs mass_scale = "lanczos").
    mass_refresh       "never" | "on-growth" | "every:N" (N ≥ 1) — see module docstring.
    safety             ≥ 1: the masses bound λ_max Δt² by 4/safety (by 4/(safety(1 + 2β)) with
                       stiffness damping), a (1 − 1/safety) stability margin for stiffening
                       between refreshes. None (the default): 1.1, or 1.3 where β > 0.
    damping_limit      upper bound on cΔt, in (0, 2).
    stiffness_damping  β ≥ 0 (≤ 1): stiffness-proportional damping besides c, the force
                       β(T^n − T^{n−1}) = βΔt K v against the motion: a mode of M⁻¹K with
                       λ = ω² is damped by c + βΔtω², so the top of the spectrum is damped
                       hard and the slow modes hardly at all. The scheme is then stable for
                       λΔt² ≤ 4/(1 + 2β), and every mass is made (1 + 2β) heavier to keep
                       safety's margin (`stability_factor`). None (the default): automatic
                       for mass = "multigrid" or "two-grid" (0 until a solve shows the slow modes
                       over-damped, then 0.25: solver.py), 0 otherwise; with mass = "cfl"
                       only 0.
    refresh_growth     "on-growth" rule (b): residual growth factor since the last mass
                       assembly that triggers a refresh, > 1.
    divergence_factor  diverged when ‖R‖₂ > divergence_factor · ‖R⁰‖₂, > 1.
    stagnation_iterations  stagnated when the best ‖R‖₂ has not fallen by 10 % over this many
                       iterations (e.g. past the crosslinks' force peak, where no equilibrium
                       exists): the step fails fast and the load stepping cuts back. Every
                       stagnation_iterations / 5 iterations (at least 1000) the rate of the
                       best ‖R‖₂ also predicts the iterations still needed; a solve that
                       would overrun max_iterations fails then ("converging too slowly"), not
                       at the limit (near a limit point ω₀ → 0 and DR crawls).
    mass_scale         "bound" | "lanczos": for "gershgorin" and "block", keep the rigorous
                       mass (λ_maxΔt² ≤ 4/safety by a norm bound) or scale it down by one
                       factor c ≤ 1 so that the Lanczos estimate of λ_max(M⁻¹K) sits at the
                       same 4/(safety Δt²) — see the module docstring. For "multigrid" the
                       bound is the V-cycle's λ_max ≤ 1, "lanczos" estimates it by CG (so for "two-grid").
    lanczos_steps      Lanczos steps of that estimate (one tangent product each), ≥ 2.
    mass_per_solve     true: compute the mass afresh at the start of every solve (the load
                       changed the stiffness); false: start a solve with the previous solve's
                       mass when there is one, relying on the mass_refresh rules (use with
                       "on-growth") to catch stiffening.
    strain_limit       ≥ 0: the largest change of any truss's stretch one iteration may make
                       (the model's `stretch_limited_fraction`); a longer step is shortened, v and
                       its momentum scaled down (solver.py, "Step length"). 0: no limit.
                       None (the default): 0.05 for mass = "multigrid" or "two-grid", whose
                       steps from rest are as long as Newton's; 0 for the others, whose
                       steps are short (and whose instability, "cfl", should fail fast).
    damaged_region_solve  for mass = "multigrid": true (the default) makes the V-cycle's
                       finest smoother solve the dofs where the damage field is > 0 exactly
                       (region_smoother.py: the bulk-only cone defeats SOR); no effect
                       without damage.
    """

    time_step: float = 1.0
    rtol: float = 1e-8
    atol: float = 1e-14
    max_iterations: int = 100000
    mass: str = "gershgorin"
    damping: str = "rayleigh"
    mass_refresh: str = "on-growth"
    safety: Optional[float] = None
    damping_limit: float = 1.9
    refresh_growth: float = 10.0
    divergence_factor: float = 1e6
    stagnation_iterations: int = 10000
    mass_scale: str = "bound"
    lanczos_steps: int = 40
    mass_per_solve: bool = True
    cfl_rule: str = "3d"
    stiffness_damping: Optional[float] = None
    damaged_region_solve: bool = True
    strain_limit: Optional[float] = None

    def __post_init__(self):
        require_number(self.time_step, "time_step", "a finite number > 0", 0, lo_open=True)
        for name in ("rtol", "atol"):
            require_number(getattr(self, name), name, "a finite number >= 0", 0)
        require(self.rtol != 0 or self.atol != 0, "rtol", "rtol and atol must not both be 0")
        require_integer(self.max_iterations, "max_iterations", "an integer >= 1", 1)
        require_choice(self.mass, "mass", _MASS, _quoted(_MASS))
        require_choice(self.cfl_rule, "cfl_rule", ("paper", "3d"),
                       '"paper" (rho = E dt^2 / h_min^2) | "3d" (rho = E dt^2 sum_i 1/h_i^2)')
        require_choice(self.damping, "damping", _DAMPING, _quoted(_DAMPING))
        self.refresh_interval  # validates mass_refresh
        if self.safety is not None:
            require_number(self.safety, "safety", "a finite number >= 1", 1)
        require_number(self.damping_limit, "damping_limit", "a number in (0, 2)", 0, 2, lo_open=True, hi_open=True)
        require_number(self.refresh_growth, "refresh_growth", "a finite number > 1", 1, lo_open=True)
        require_number(self.divergence_factor, "divergence_factor", "a finite number > 1", 1, lo_open=True)
        require_integer(self.stagnation_iterations, "stagnation_iterations", "an integer >= 1", 1)
        require_choice(self.mass_scale, "mass_scale", _MASS_SCALE, _quoted(_MASS_SCALE))
        if self.mass_scale == "lanczos" and self.mass == "cfl":
            raise InputError("mass_scale", '"lanczos" scales the tangent-based masses: '
                             'mass = "gershgorin" or "block"')
        if self.damping == "spectral" and self.mass_scale != "lanczos":
            raise InputError("damping", '"spectral" takes its frequency from the Lanczos '
                             'estimate of the mass: mass_scale = "lanczos"')
        require_integer(self.lanczos_steps, "lanczos_steps", "an integer >= 2", 2)
        if self.stiffness_damping is not None:
            require_number(self.stiffness_damping, "stiffness_damping", "a number in [0, 1]", 0, 1)
            if self.mass == "cfl" and self.stiffness_damping != 0:
                raise InputError("stiffness_damping", 'must be 0 with mass = "cfl" (a lumped mass '
                                 'the solver does not scale cannot make room for it)')
        require_bool(self.mass_per_solve, "mass_per_solve")
        require_bool(self.damaged_region_solve, "damaged_region_solve")
        if self.strain_limit is not None:
            require_number(self.strain_limit, "strain_limit", "a finite number >= 0 (0: no limit)", 0)

    @property
    def step_strain_limit(self) -> float:
        """strain_limit in force: the option, or its default for the mass (0: no limit)."""
        if self.strain_limit is not None:
            return float(self.strain_limit)
        return STRAIN_LIMIT if self.mass in CYCLE_MASSES else 0.0

    @property
    def stiffness_damping_auto(self) -> bool:
        """None with the V-cycle mass: β is switched on by the solver where it pays."""
        return self.stiffness_damping is None and self.mass in CYCLE_MASSES

    @property
    def stiffness_damping_ratio(self) -> float:
        """β where stiffness damping is on: the option, or its default for the mass."""
        if self.stiffness_damping is not None:
            return float(self.stiffness_damping)
        return STIFFNESS_DAMPING_MULTIGRID if self.mass in CYCLE_MASSES else 0.0

    @property
    def stability_factor(self) -> float:
        """safety · (1 + 2β) at the start of a solve: the tangent-based masses bound
        λ_max(M⁻¹K)Δt² by 4/stability_factor, the stability limit 4/(1 + 2β) over safety
        (β = 0 until the solver switches it on, for the automatic choice)."""
        return self.damped_stability_factor if not self.stiffness_damping_auto else self._safety(0.0)

    @property
    def damped_stability_factor(self) -> float:
        """safety · (1 + 2β) with β on."""
        beta = self.stiffness_damping_ratio
        return self._safety(beta) * (1.0 + 2.0 * beta)

    def _safety(self, beta: float) -> float:
        if self.safety is not None:
            return float(self.safety)
        return SAFETY_STIFFNESS_DAMPED if beta > 0 else SAFETY

    @property
    def refresh_interval(self) -> Optional[int]:
        """N of "every:N"; None for "never" and "on-growth"."""
        allowed = '"never" | "on-growth" | "every:N" with an integer N >= 1'
        r = self.mass_refresh
        require(isinstance(r, str), "mass_refresh", allowed)
        if r in ("never", "on-growth"):
            return None
        if r.startswith("every:"):
            tail = r[len("every:"):]
            if tail.isdigit() and int(tail) >= 1:
                return int(tail)
        raise InputError("mass_refresh", allowed)
