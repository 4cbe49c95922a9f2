"""Arc-length continuation (Riks, Crisfield) on a model of `protocol.Model`: the equilibrium
path R(u; λ) = 0 followed by arc length, through limit points of the load in either direction.

Step n + 1 from the converged point (u_n, λ_n), arc length Δs (the metric: `constraint.py`):

- predictor: along the tangent σ_n (t_n, 1), t_n = K⁻¹f at the point (f = −∂R/∂λ, the model's
  `load_vector`), Δλ = σ_n Δs/‖(t_n, 1)‖. σ_n keeps the tangent going the way the last step
  went (its inner product with that step's increment is positive): unlike the sign of det K it
  needs no inertia, and it turns the load round at a limit point by itself;
- corrector (bordering): per iteration one tangent K(u), one factorisation, two back-solves
  δu_R = −K⁻¹R, δu_F = K⁻¹f(u) (f at u: a follower load depends on it), and δλ from the
  constraint ‖(Δu + δu_R + δλ δu_F, Δλ + δλ)‖ = Δs, of the two roots the one closest in
  direction to the increment so far; converged on ‖R‖₂ (`options.py`);
- at the converged point one more factorisation gives its inertia (stability) and t_{n+1}, the
  next predictor's; σ changing between points is a limit point, refined on the arc from u_n
  (`stability.py`); the step that crosses target_load is redone under load control onto it.

A failed attempt (no convergence, a missed constraint, a failed factorisation) is retried from
(u_n, λ_n) with half the arc length, down to min_arc_length; then the step fails and the model
keeps (u_n, λ_n). The next arc length is adapted to the iterations (`options.next_arc_length`).

Per-step control for the workflow layer: `start(...)` (optionally from a saved direction, arc
length and scale: a restart), `advance()` one step, `finished`/`reason`; `trace()` runs them all.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

from petsc4py import PETSc

from .constraint import ArcMetric
from .options import ArcLengthOptions
from .records import ArcStep, ArcTrace, BifurcationPoint, LimitPoint
from .stability import LimitBracket, classify
from .tangent import FactorisationFailed, TangentSystem


class _Point:
    """A point of the path: state u, load, and at a converged point the tangent t = K⁻¹f, tᵀt,
    the direction σ and the negative pivots of K."""

    def __init__(self, model):
        self.u, self.t = model.create_vector(), model.create_vector()
        self.load, self.tt, self.sign, self.pivots = 0.0, 0.0, 1, None

    def destroy(self):
        self.u.destroy()
        self.t.destroy()


def infinity_norm(x) -> float:
    """The default displacement metric: ‖u‖∞ (collective)."""
    return x.norm(PETSc.NormType.INFINITY)


class ArcLengthSolver:
    """Arc-length continuation of `model` (see the module docstring); `close()` destroys its
    PETSc objects (also a context manager). metric(x) -> float (collective; called with the
    model's state set to x, so it may read either) measures a state for the records, the limit
    points and options.max_displacement (default ‖x‖∞, mm)."""

    def __init__(self, model, options: ArcLengthOptions, metric: Optional[Callable] = None):
        if options.target_load is None:
            raise ValueError("ArcLengthOptions.target_load must be set (a scene's is the run's last IOP level)")
        self.model, self.options = model, options
        self.metric = metric or infinity_norm
        symmetric = bool(model.tangent_is_symmetric)
        self.system = TangentSystem(model, options.to_petsc(symmetric), options.stability == "inertia")
        self._base, self._trial, self._spare = _Point(model), _Point(model), _Point(model)
        self._R, self._f, self._dR, self._dF, self._w, self._du, self.increment = (
            model.create_vector() for _ in range(7))
        self.load_increment, self.arc_length, self.displacement_scale, self.force_scale = 0.0, None, None, None
        self.step, self.finished, self.reason, self._metric = 0, False, "", None
        self.limit_points: list[LimitPoint] = []
        # (load, state Vec) of each refined limit point, for diagnostics (e.g. the tangent's
        # lowest eigenvalue there); destroyed by close()
        self.limit_states: list = []

    # -- start and restart ---------------------------------------------------------------------
    def start(self, increment=None, load_increment: float = 0.0, arc_length: Optional[float] = None,
              displacement_scale: Optional[float] = None, force_scale: Optional[float] = None,
              step: int = 0) -> None:
        """Start from the model's current state and load (an equilibrium). A restart passes what
        the interrupted solver had: `increment` (Vec, copied) and `load_increment`, its last
        step's (Δu, Δλ), which set the direction; its `arc_length`, `displacement_scale` (ū) and
        `force_scale` (‖f‖ at the first start: the residual tolerance's), all in absolute units,
        and `step`. Without them the path starts raising the load towards
        target_load with the initial arc length. Raises FactorisationFailed if the tangent at
        the start cannot be factored, ValueError if the load vector is zero there."""
        base, o = self._base, self.options
        self.model.state.copy(base.u)
        base.load = float(self.model.load_parameter)
        self._tangent_at(base)
        scale = displacement_scale or math.sqrt(base.tt)
        self.arc = ArcMetric(o.psi, scale)
        self.displacement_scale = scale
        self.force_scale = force_scale or self._f.norm()
        self._tol = max(o.atol, o.rtol * abs(o.target_load) * self.force_scale)
        if increment is not None:
            increment.copy(self.increment)
            self.load_increment = float(load_increment)
            base.sign = self._direction(base, self.increment, self.load_increment)
        else:
            self.increment.set(0.0)
            self.load_increment = 0.0
            base.sign = 1 if o.target_load >= base.load else -1
        self.arc_length = arc_length or o.arc_lengths()[0]
        self.step, self.finished, self.reason = step, False, ""
        self._metric = self._measure(base.u)

    def _measure(self, u) -> float:
        self.model.set_state(u)
        return float(self.metric(u))

    def _tangent_at(self, p: _Point) -> None:
        """t = K⁻¹ f at p (its load set), tᵀt and the inertia of K there."""
        self.model.set_load_parameter(p.load)
        self.model.load_vector(p.u, self._f)
        self.system.factor(p.u)
        p.pivots = self.system.negative_pivots()
        self.system.solve(self._f, p.t)
        p.tt = float(p.t.dot(p.t))

    def _direction(self, p: _Point, du, dlam: float) -> int:
        """σ at p: the tangent's sign along the increment (du, dlam) that reached it."""
        return 1 if self.arc.inner(p.t.dot(du), 1.0, dlam) >= 0 else -1

    # -- one step ------------------------------------------------------------------------------
    def advance(self) -> ArcStep:
        """One converged step (with its cut-backs), or a failed one that ends the trace."""
        if self.arc_length is None:
            self.start()
        if self.finished:
            raise RuntimeError(f"the trace has ended ({self.reason}); start() it again to go on")
        base, trial, o = self._base, self._trial, self.options
        ds, min_ds = self.arc_length, o.arc_lengths()[1]
        cutbacks = 0
        while True:
            ok, iterations, norms, why = self._arc_step(base, ds, trial)
            if ok:
                break
            if ds <= min_ds * (1 + 1e-12):
                return self._fail(why, cutbacks, iterations, norms)
            cutbacks, ds = cutbacks + 1, max(0.5 * ds, min_ds)
        crossed = self._crosses_target(base.load, trial.load)
        on_target = crossed and self._land(base, ds)
        trial = self._trial  # _land may have swapped in the landed point
        limit, bifurcation = classify(base.sign, trial.sign, base.pivots, trial.pivots)
        point = self._refine(base, trial, ds) if limit else None
        branch = self._bisect_bifurcation(base, trial, ds) if bifurcation else None
        self.step += 1
        trial.u.copy(self.increment)
        self.increment.axpy(-1.0, base.u)
        self.load_increment = trial.load - base.load
        self.arc_length = o.next_arc_length(ds, iterations, cutbacks > 0)
        self._base, self._trial = trial, base
        self.model.set_load_parameter(trial.load)
        self._metric = self._measure(trial.u)  # (and the model keeps the new point)
        if point is not None:
            self.limit_points.append(point)
        record = ArcStep(self.step, True, float(trial.load), ds, iterations, norms, cutbacks, trial.pivots,
                         None if trial.pivots is None else trial.pivots == 0, trial.sign, point,
                         bifurcation, self._metric, on_target, bifurcation_point=branch)
        self._check_end(crossed, on_target)
        return record

    def _arc_step(self, base: _Point, ds: float, p: _Point):
        """Predictor and bordering corrector from base with arc length ds into p (converged: its
        tangent and direction too). (converged, iterations, ‖R‖ history, reason)."""
        model, o, arc = self.model, self.options, self.arc
        R, f, dR, dF, w, du = self._R, self._f, self._dR, self._dF, self._w, self._du
        dlam = base.sign * ds / arc.tangent_norm(base.tt)
        base.t.copy(du)
        du.scale(dlam)
        norms = []
        try:
            for it in range(o.max_iterations + 1):
                p.u.waxpy(1.0, du, base.u)
                p.load = base.load + dlam
                model.set_load_parameter(p.load)
                model.residual(p.u, R)
                norms.append(R.norm())
                if not math.isfinite(norms[-1]):
                    return False, it, norms, "residual norm is not finite"
                if norms[-1] <= self._tol:
                    self._tangent_at(p)
                    p.sign = self._direction(p, du, dlam)
                    return True, it, norms, ""
                if it == o.max_iterations:
                    break
                model.load_vector(p.u, f)
                self.system.factor(p.u)
                self.system.solve(R, dR)
                dR.scale(-1.0)
                self.system.solve(f, dF)
                w.waxpy(1.0, du, dR)
                (ww, wf), ff, (uw, uf) = w.mDot([w, dF]), dF.dot(dF), du.mDot([w, dF])
                root = arc.choose(arc.roots(ww, wf, ff, dlam, ds), uw, uf, dlam)
                if root is None:
                    return False, it + 1, norms, "the corrector missed the arc-length constraint"
                w.copy(du)
                du.axpy(root, dF)
                dlam += root
        except FactorisationFailed as err:
            return False, len(norms), norms, str(err)
        return False, o.max_iterations, norms, f"no convergence in {o.max_iterations} corrector iterations"

    def _crosses_target(self, before: float, after: float) -> bool:
        target = self.options.target_load
        return before != target and (after == target or (before < target) != (after < target))

    def _land(self, base: _Point, ds: float) -> bool:
        """Redo the step that crossed target_load under load control (Newton at λ = target from
        the tangent predictor) into the spare point; swap it in if it converged within about one
        arc length of base (not on another branch). Whether it did."""
        model, o, p = self.model, self.options, self._spare
        target = o.target_load
        p.load = target
        p.u.waxpy(target - base.load, base.t, base.u)
        model.set_load_parameter(target)
        try:
            for _ in range(o.max_iterations + 1):
                model.residual(p.u, self._R)
                norm = self._R.norm()
                if not math.isfinite(norm):
                    return False
                if norm <= self._tol:
                    break
                self.system.factor(p.u)
                self.system.solve(self._R, self._dR)
                p.u.axpy(-1.0, self._dR)
            else:
                return False
            self._du.waxpy(-1.0, base.u, p.u)
            if math.sqrt(self.arc.inner(self._du.dot(self._du), p.load - base.load, p.load - base.load)) > 2 * ds:
                return False
            self._tangent_at(p)
            p.sign = self._direction(p, self._du, p.load - base.load)
        except FactorisationFailed:
            return False
        self._trial, self._spare = p, self._trial
        return True

    def _refine(self, base: _Point, trial: _Point, ds: float) -> LimitPoint:
        """The limit point between base and trial: the zero of dλ/ds on the arc from base
        (`stability.LimitBracket`), each evaluation an arc step from base into the spare point."""
        arc, o, p = self.arc, self.options, self._spare
        rate = lambda q: arc.load_rate(q.tt, q.sign)  # noqa: E731
        bracket = LimitBracket(0.0, rate(base), ds, rate(trial))
        ends = sorted([(0.0, base), (ds, trial)], key=lambda e: abs(rate(e[1])))
        best_s, best_load, best_rate = ends[0][0], ends[0][1].load, rate(ends[0][1])
        best_metric = self._measure(ends[0][1].u)
        best_u = ends[0][1].u.copy()
        evaluations = 0
        for _ in range(o.max_refinements):
            if bracket.load_error(best_rate) <= o.limit_tolerance * abs(best_load) or bracket.width <= 1e-14 * ds:
                break
            s = bracket.next()
            ok = self._arc_step(base, s, p)[0]
            evaluations += 1
            if not ok:
                break
            bracket.update(s, rate(p))
            if abs(rate(p)) < abs(best_rate):
                best_s, best_load, best_rate, best_metric = s, p.load, rate(p), self._measure(p.u)
                p.u.copy(best_u)
        self.limit_states.append((float(best_load), best_u))
        error = bracket.load_error(best_rate)
        refined = error <= o.limit_tolerance * abs(best_load)
        return LimitPoint(float(best_load), float(best_metric), self.step + 1,
                          "maximum" if base.sign > 0 else "minimum", float(best_s), float(error), evaluations,
                          bool(refined))

    def _bisect_bifurcation(self, base: _Point, trial: _Point, ds: float) -> BifurcationPoint:
        """Bisection on the arc from base for where the pivot count changes (each evaluation an
        arc step from base into the spare point), until the bracket's loads agree to
        limit_tolerance."""
        o, p = self.options, self._spare
        lo, hi, load_lo, load_hi = 0.0, ds, base.load, trial.load
        evaluations = 0
        while evaluations < o.max_refinements and abs(load_hi - load_lo) > o.limit_tolerance * abs(load_hi):
            s = 0.5 * (lo + hi)
            evaluations += 1
            if not self._arc_step(base, s, p)[0]:
                break
            if p.pivots == base.pivots:
                lo, load_lo = s, p.load
            else:
                hi, load_hi = s, p.load
        refined = abs(load_hi - load_lo) <= o.limit_tolerance * abs(load_hi)
        return BifurcationPoint(0.5 * (load_lo + load_hi), (float(load_lo), float(load_hi)), self._measure(base.u),
                                self.step + 1, 0.5 * (lo + hi), (base.pivots, trial.pivots), evaluations,
                                bool(refined))

    def _check_end(self, crossed: bool, on_target: bool) -> None:
        o = self.options
        if on_target:
            self.finished, self.reason = True, "target_load reached"
        elif crossed:  # rare: the load-controlled landing failed; the point just beyond is kept
            self.finished, self.reason = True, "target_load passed (the landing on it did not converge)"
        elif o.max_displacement is not None and self._metric >= o.max_displacement:
            self.finished, self.reason = True, "max_displacement reached"
        elif self.step >= o.max_steps:
            self.finished, self.reason = True, "max_steps reached"

    def _fail(self, why: str, cutbacks: int, iterations: int, norms) -> ArcStep:
        """End the trace at the last converged point (the model keeps it)."""
        base = self._base
        self.model.set_state(base.u)
        self.model.set_load_parameter(base.load)
        self.finished = True
        self.reason = (f"no convergence after {cutbacks} cut-backs to min_arc_length "
                       f"(last converged load {base.load:.6g}): {why}")
        return ArcStep(self.step + 1, False, base.load, self.arc_length, iterations, list(norms), cutbacks,
                       base.pivots, None if base.pivots is None else base.pivots == 0, base.sign, None,
                       False, self._metric, False, self.reason)

    # -- the whole trace -----------------------------------------------------------------------
    def trace(self, on_step: Optional[Callable[[ArcStep], None]] = None) -> ArcTrace:
        """advance() until the trace ends (target_load, max_displacement, max_steps or a failed
        step); on_step(record) after each step. Starts from the model's state unless start() was
        called."""
        if self.arc_length is None:
            self.start()
        out = ArcTrace()
        while not self.finished:
            record = self.advance()
            out.steps.append(record)
            if record.limit_point is not None:
                out.limit_points.append(record.limit_point)
            if record.bifurcation_point is not None:
                out.bifurcation_points.append(record.bifurcation_point)
            if on_step is not None:
                on_step(record)
        out.reason, out.converged = self.reason, all(s.converged for s in out.steps)
        return out

    def close(self) -> None:
        """Destroy the KSP, the tangent and every vector."""
        if self.system is None:
            return
        self.system.close()
        for p in (self._base, self._trial, self._spare):
            p.destroy()
        for v in (self._R, self._f, self._dR, self._dF, self._w, self._du, self.increment):
            v.destroy()
        for _, v in self.limit_states:
            v.destroy()
        self.limit_states = []
        self.system = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
