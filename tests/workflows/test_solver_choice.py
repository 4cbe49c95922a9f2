"""`solver.newton.linear_solver = "auto"` (the default): the direct solver up to the stated size
where its predicted peak fits the machine's memory, GMRES + GAMG beyond that size or where only
it fits (workflows/memory.py's model, not timings); a scene that names a solver keeps it."""

import pytest

from cornea_fenicsx.solvers.newton_options import NewtonOptions
from cornea_fenicsx.workflows import memory
from cornea_fenicsx.workflows.memory import GIB, LIMIT_ENV, choose_linear_solver, scene_estimate

BIG = "[mesh]\nn_meridian = 120\nn_layers = 5\nsymmetry = \"quarter\"\n"


def test_auto_is_the_scene_default_and_is_never_given_to_a_solver(scene_factory):
    _, scene = scene_factory()
    assert scene.solver.newton.linear_solver == "auto"
    with pytest.raises(ValueError, match="auto"):
        NewtonOptions(linear_solver="auto").to_petsc(True)


@pytest.mark.parametrize("room, expected", [("ample", "direct"), ("between", "gmres-gamg")])
def test_auto_follows_the_predicted_factor_memory(scene_factory, monkeypatch, room, expected):
    """room: a memory limit ten times the direct solver's estimate, or between GMRES + GAMG's
    and the direct solver's (only the iterative solver fits)."""
    _, scene = scene_factory(BIG)
    direct, _ = scene_estimate(scene, 1, "lu")
    gamg, _ = scene_estimate(scene, 1, "gmres-gamg")
    assert gamg < 0.7 * direct  # the model at this size (120 x 5 quarter): 0.74 against 1.29 GB
    limit = 10 * direct if room == "ample" else 0.5 * (gamg + direct)
    monkeypatch.setenv(LIMIT_ENV, str(limit / GIB))
    choice = choose_linear_solver(scene)
    assert choice.linear_solver == expected and choice.why.startswith("auto")


def test_a_named_solver_is_kept(scene_factory, monkeypatch):
    monkeypatch.setenv(LIMIT_ENV, "0.01")
    _, scene = scene_factory('[solver.newton]\nlinear_solver = "lu"\n')
    assert choose_linear_solver(scene).linear_solver == "lu"


def test_the_run_records_its_choice(scene_factory, tmp_path):
    from mpi4py import MPI

    from cornea_fenicsx.workflows.run import Job

    _, scene = scene_factory('[mesh]\nn_meridian = 8\nsymmetry = "quarter"\n[loading]\niop_mmHg = [5.0]\n'
                             '[output]\nfields = false\nplots = false\nclinical = false\n')
    summary = Job(scene, tmp_path / "out", MPI.COMM_WORLD, quiet=True).run()
    if MPI.COMM_WORLD.rank == 0:
        assert summary["linear_solver"]["chosen"] == "direct"
        assert summary["scene"]["solver"]["newton"]["linear_solver"] == "auto"


@pytest.mark.parametrize("n_meridian", [8, 26])
def test_auto_turns_iterative_above_the_stated_size(scene_factory, monkeypatch, n_meridian):
    """The switch is at ITERATIVE_ABOVE_DOFS dofs of the part solved: moved to just below and
    just above a small mesh's predicted size, it flips the choice there."""
    monkeypatch.setenv(LIMIT_ENV, "inf")
    _, scene = scene_factory(f'[mesh]\nn_meridian = {n_meridian}\nsymmetry = "quarter"\n')
    dofs = scene_estimate(scene, 1, "lu")[1].dofs
    assert choose_linear_solver(scene).linear_solver == "direct"  # small: below the shipped size
    monkeypatch.setattr(memory, "ITERATIVE_ABOVE_DOFS", dofs)
    assert choose_linear_solver(scene).linear_solver == "direct"
    monkeypatch.setattr(memory, "ITERATIVE_ABOVE_DOFS", dofs - 1)
    choice = choose_linear_solver(scene)
    assert choice.linear_solver == "gmres-gamg" and f"{dofs:,} dofs" in choice.why


def test_auto_is_iterative_at_a_quarter_million_dofs(scene_factory, monkeypatch):
    monkeypatch.setenv(LIMIT_ENV, "inf")
    _, scene = scene_factory('[mesh]\nn_meridian = 236\nn_layers = 5\nsymmetry = "quarter"\n')
    assert scene_estimate(scene, 1, "lu")[1].dofs == 254_898
    assert choose_linear_solver(scene).linear_solver == "gmres-gamg"
