"""Dynamic relaxation as a load-step solver of a model (`solvers/protocol.py`): wraps the
generic `DynamicRelaxation` of `solver.py`."""

from __future__ import annotations

from ..stepping import LinearPredictor, StepResult
from .cfl import cfl_mass_vector
from .options import DynamicRelaxationOptions
from .solver import DynamicRelaxation

HISTORY_SAMPLES = 200  # residual and kinetic-energy histories kept per step (thinned evenly)


def _thinned(history: list) -> list:
    return history[::max(1, len(history) // HISTORY_SAMPLES)]


class RelaxationStepSolver:
    """`solve_step` relaxes the model to equilibrium at its current IOP.

    Converged when ||R||_2 <= rtol ||F||_2, F the IOP force vector at the step's start state
    (the predicted one). predictor: start each step from the linear extrapolation of the last
    two converged states (`stepping.LinearPredictor`) instead of the last one.
    `close()` destroys the vectors and matrices it and its DR solver hold.
    """

    # Every converged sub-step lets the load stepping grow the next one (`stepping.ramp`): DR's
    # iterations grow with the log of a step's initial residual, its sub-steps' number with
    # their inverse size, so after a cut-back the increment should come back (with Newton's
    # rule, ≤ 4 iterations, it never did: a run cut back once crept on at a quarter step)
    easy_iterations = None

    def __init__(self, model, options: DynamicRelaxationOptions = DynamicRelaxationOptions(),
                 monitor=None, predictor: bool = True, two_grid=None):
        """two_grid: for mass = "two-grid", its coarse level (`two_grid_mass.TwoGridLevels`,
        with a `close()`; closed with this solver). No fine tangent is assembled then."""
        self.model, self.options, self._two_grid = model, options, two_grid
        self.predictor = LinearPredictor(model, predictor)
        self._cfl = cfl_mass_vector(model, options.time_step, options.cfl_rule) if options.mass == "cfl" else None
        self._tangent = model.create_matrix() if options.mass not in ("cfl", "two-grid") else None
        self._nullspace, self._nullspace_storage = (
            model.rigid_body_modes() if options.mass == "multigrid" else (None, None))
        self.dr = DynamicRelaxation(
            residual=model.residual, tangent=model.jacobian, options=options,
            comm=model.comm, cfl_mass=self._cfl, monitor=monitor, tangent_matrix=self._tangent,
            mass_blocks=model.column_blocks() if options.mass == "block" else None,
            near_nullspace=self._nullspace,
            region_dofs=model.damaged_dofs() if options.mass == "multigrid" else None,
            two_grid=two_grid,
            stretch_limited_fraction=(model.stretch_limited_fraction
                                      if options.step_strain_limit > 0 else None))
        self.x = model.create_vector()
        self.entry = model.create_vector()

    def solve_step(self) -> StepResult:
        self.model.state.copy(self.entry)
        self.entry.copy(self.x)
        predicted = self.predictor.predict(self.x)
        if predicted:
            self.model.set_state(self.x)  # ||F|| of the follower load at the predicted state
        result = self.dr.solve(self.x, self.model.external_force_norm())
        if not result.converged and predicted:
            self.entry.copy(self.x)  # DR restored the prediction; the step's entry state is u_n
        # x holds the relaxed state, or the entry state after a failure;
        # model.u holds whatever the last residual call evaluated, so always reset it from x
        self.model.set_state(self.x)
        if result.converged:
            self.predictor.accept(self.x)
        extra = {"residual_history": _thinned(result.residual_history),
                 "kinetic_energy_history": _thinned(result.kinetic_energy_history),
                 "mass_assemblies": result.mass_assemblies, "kinetic_resets": result.kinetic_resets,
                 "take_backs": result.take_backs, "limited_steps": result.limited_steps,
                 "omega": result.omega, "mass_scale": result.mass_scale,
                 "stiffness_damping": result.stiffness_damping, "predicted": predicted}
        return StepResult(result.converged, result.iterations, result.reason,
                          [result.residual_history[0], result.residual_norm], extra)

    def close(self) -> None:
        self.predictor.close()
        self.dr.close()
        if self._two_grid is not None:
            self._two_grid.close()
            self._two_grid = None
        for obj in (self._cfl, self._tangent, self.x, self.entry, self._nullspace):
            if obj is not None:
                obj.destroy()
        self._cfl = self._tangent = self.x = self.entry = self._nullspace = None
        self._nullspace_storage = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
