"""The load stepping's growth after a cut-back (`stepping.ramp`): a solver says what an easy
sub-step is (`easy_iterations`); dynamic relaxation calls every converged one easy, so that a
cut-back at the unloaded start does not leave the rest of the run at half steps."""

import pytest

from cornea_fenicsx.solvers.stepping import StepResult, ramp


class FromRestOnlySmallSteps:
    """Fails a sub-step that starts from the unloaded state with more than 1 mmHg; every other
    sub-step converges, in 50 iterations (never 'easy' by Newton's rule of <= 4)."""

    def __init__(self):
        self.converged_at, self.trial = 0.0, 0.0

    def set_iop(self, p):
        self.trial = p

    def solve_step(self):
        if self.converged_at == 0.0 and self.trial > 1.0:
            return StepResult(False, 3, "diverged")
        self.converged_at = self.trial
        return StepResult(True, 50, "converged")


class EveryStepEasy(FromRestOnlySmallSteps):
    easy_iterations = None


@pytest.mark.parametrize("solver_class, substeps", [(EveryStepEasy, [2, 1, 1, 1]),
                                                    (FromRestOnlySmallSteps, [2, 2, 2, 2])])
def test_the_increment_grows_back_after_a_cut_back_where_the_solver_says_so(solver_class, substeps):
    solver = solver_class()
    records = ramp([2.0, 4.0, 6.0, 8.0], solver.set_iop, solver)
    assert [r.substeps for r in records] == substeps
    assert [r.cutbacks for r in records] == [1, 0, 0, 0]
    assert solver.converged_at == 8.0

