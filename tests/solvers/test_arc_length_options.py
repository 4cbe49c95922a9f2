"""ArcLengthOptions: pure Python (no PETSc), every bad value refused with one line naming the
field; the arc-length adaptation and the direct solver's options; the constraint's roots and
the limit-point bracket (pure helpers of the solver)."""

import math
import subprocess
import sys

import pytest

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.solvers.arc_length.constraint import ArcMetric
from cornea_fenicsx.solvers.arc_length.options import ArcLengthOptions
from cornea_fenicsx.solvers.arc_length.stability import LimitBracket, classify

BAD = [
    ("target_load", 0.0), ("target_load", math.inf), ("target_load", "1"), ("target_load", True),
    ("initial_arc_length", 0.0), ("min_arc_length", -1e-3), ("max_arc_length", math.nan),
    ("initial_arc_length", 0.5),  # > max_arc_length
    ("rtol", 1.0), ("rtol", -1e-3), ("atol", -1.0),
    ("max_iterations", 0), ("max_iterations", 2.0), ("desired_iterations", 0), ("desired_iterations", 13),
    ("growth_limit", 0.5), ("psi", -1.0), ("psi", math.inf), ("stability", "det"),
    ("limit_tolerance", 0.0), ("limit_tolerance", 1.0), ("max_refinements", -1), ("max_steps", 0),
    ("max_displacement", 0.0), ("max_displacement", "far"), ("petsc_options", [("ksp_type", "cg")]),
]


@pytest.mark.parametrize("field, value", BAD, ids=[f"{f}={v!r}" for f, v in BAD])
def test_a_bad_value_names_its_field(field, value):
    kwargs = {"target_load": 1.0, field: value}
    with pytest.raises(InputError) as err:
        ArcLengthOptions(**kwargs)
    assert err.value.field == field
    assert "\n" not in str(err.value) and str(err.value).startswith(f"{field}: ")


def test_rtol_and_atol_not_both_zero():
    with pytest.raises(InputError, match="rtol: rtol and atol must not both be 0"):
        ArcLengthOptions(target_load=1.0, rtol=0.0, atol=0.0)


@pytest.mark.serial  # a fresh interpreter: not under mpirun (its MPI would clash with the parent's)
def test_the_options_load_no_petsc():
    code = ("import sys; from cornea_fenicsx.solvers.arc_length.options import ArcLengthOptions; "
            "ArcLengthOptions(target_load=-2.0, psi=0.0, max_displacement=1.5); "
            "assert 'petsc4py' not in sys.modules and 'dolfinx' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_arc_length_adapts_to_the_iterations():
    o = ArcLengthOptions(target_load=-2.0, desired_iterations=4, growth_limit=2.0)
    assert o.arc_lengths() == (0.1, 2e-6, 0.5)  # fractions of |target_load|
    assert o.next_arc_length(0.1, 4, False) == pytest.approx(0.1)
    assert o.next_arc_length(0.1, 1, False) == pytest.approx(0.2)       # easy: × sqrt(4) = 2
    assert o.next_arc_length(0.1, 0, False) == pytest.approx(0.2)       # predictor converged
    assert o.next_arc_length(0.1, 9, False) == pytest.approx(0.1 * 2 / 3)  # hard: × sqrt(4/9)
    assert o.next_arc_length(0.1, 100, False) == pytest.approx(0.05)    # at most halved
    assert o.next_arc_length(0.1, 1, True) == pytest.approx(0.1)        # no growth after a cut-back
    assert o.next_arc_length(0.4, 1, False) == pytest.approx(0.5)       # max_arc_length


def test_the_direct_solver_follows_the_tangent_symmetry():
    o = ArcLengthOptions(target_load=1.0)
    assert o.to_petsc(True) == {"ksp_type": "preonly", "pc_type": "cholesky", "pc_factor_mat_solver_type": "mumps",
                                "mat_mumps_icntl_7": 5, "mat_mumps_icntl_13": 1}
    assert o.to_petsc(False) == {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}
    assert "mat_mumps_icntl_13" not in ArcLengthOptions(target_load=1.0, stability="none").to_petsc(True)
    assert ArcLengthOptions(target_load=1.0, petsc_options={"mat_mumps_icntl_7": 2}).to_petsc(True)["mat_mumps_icntl_7"] == 2


def test_the_constraint_roots_lie_on_the_sphere_and_the_forward_one_is_chosen():
    arc = ArcMetric(psi=1.0, scale=2.0)
    # a 1-dof path: w = Δu + δu_R, δu_F; increment so far (Δu, Δλ)
    du, dlam, dR, dF, ds = 0.3, 0.1, 0.05, 1.5, 0.25
    w = du + dR
    roots = arc.roots(w * w, w * dF, dF * dF, dlam, ds)
    assert len(roots) == 2
    for r in roots:
        assert math.isclose(arc.inner((w + r * dF) ** 2, dlam + r, dlam + r), ds * ds, rel_tol=1e-12)
    chosen = arc.choose(roots, du * w, du * dF, dlam)
    other = [r for r in roots if r != chosen][0]
    assert arc.inner(du * (w + chosen * dF), dlam, dlam + chosen) > arc.inner(du * (w + other * dF), dlam, dlam + other)
    assert arc.roots(100.0, 0.0, 1.0, 0.0, 0.1) == ()  # the sphere is missed
    assert arc.load_rate(4.0, -1) == -1.0  # on the linear start (‖t‖ = ū = 2) dλ/ds = σ, whatever ψ
    assert ArcMetric(psi=0.0, scale=2.0).load_rate(4.0, 1) == 1.0
    with pytest.raises(ValueError):
        ArcMetric(1.0, 0.0)


def test_the_limit_bracket_finds_an_extremum():
    """λ(s) = 1 − (s − 0.3)² + 0.5 (s − 0.3)³ on [0, 1]: τ = λ′, a maximum at s = 0.3."""
    lam = lambda s: 1 - (s - 0.3) ** 2 + 0.5 * (s - 0.3) ** 3  # noqa: E731
    tau = lambda s: -2 * (s - 0.3) + 1.5 * (s - 0.3) ** 2  # noqa: E731
    b = LimitBracket(0.0, tau(0.0), 1.0, tau(1.0))
    for _ in range(30):
        s = b.next()
        b.update(s, tau(s))
        if b.load_error(tau(s)) <= 1e-14:
            break
    assert abs(s - 0.3) < 1e-6 and abs(lam(s) - 1.0) <= 2e-14
    assert classify(1, -1, 0, 1) == (True, False)
    assert classify(1, 1, 0, 1) == (False, True)
    assert classify(1, 1, None, 1) == (False, False)
