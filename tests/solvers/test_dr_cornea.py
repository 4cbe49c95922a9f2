"""Dynamic relaxation on the cornea model (issue 5): agreement with Newton on the healthy-inflation
scene, serial = parallel, the mass rules (Gershgorin, block, the paper's CFL rule and where it
fails), kinetic damping, and the load-step predictor shared with Newton.

The scene is demos/healthy-inflation.toml (N_M = 26, N_L = 3, clamped limbus, IOP 0 -> 30 mmHg
in 10 levels) on its quarter model, which gives the full model's answer to 1e-8
(tests/fem/test_newton_model.py).

Why rtol = 1e-8 guarantees the agreement: near the solution u* the DR error is
δu = K⁻¹R, so ‖δu‖₂ ≤ ‖R‖₂/λ_min(K) ≤ rtol ‖F‖₂/λ_min(K). Measured on this mesh (dense
eigenvalues of the assembled tangent at the Newton solutions): ‖F‖₂/λ_min = 2.0 mm at 3 mmHg
and 7.3 mm at 30 mmHg, with apex displacements 0.040 and 0.165 mm, so |δ apex| / apex ≤ ‖δu‖₂ /
apex ≤ 51 rtol (3 mmHg) and 44 rtol (30 mmHg), and max|δu| / max|u| ≤ ‖F‖₂/(λ_min max|u|)
rtol = 45 rtol. rtol = 1e-8 bounds the apex error by 5e-7 and the field error by 5e-7: 20x
and 200x inside the 1e-5 and 1e-4 asked for (observed: 5e-8 and 4e-8).
"""

import numpy as np
import pytest
from mpi4py import MPI

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)
from petsc4py import PETSc

from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters
from cornea_fenicsx.fem.mesh import create
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.solvers.dynamic_relaxation.cfl import cfl_mass_vector
from cornea_fenicsx.solvers.dynamic_relaxation import multigrid_mass
from cornea_fenicsx.solvers.dynamic_relaxation.multigrid_mass import BOUND_THETA
from cornea_fenicsx.fem.parameters import ModelParameters
from cornea_fenicsx.solvers.dynamic_relaxation.options import DynamicRelaxationOptions
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.dynamic_relaxation.step_solver import RelaxationStepSolver
from cornea_fenicsx.solvers.stepping import LinearPredictor, ramp

LEVELS = [3.0 * (k + 1) for k in range(10)]  # the scene's 10 levels to 30 mmHg
RTOL = 1e-8  # see the module docstring
_MESHES = {}


def _mesh(n_m, symmetry="quarter", comm=MPI.COMM_WORLD):
    key = (n_m, symmetry, comm.size)
    if key not in _MESHES:
        _MESHES[key] = create(CorneaGeometry(), MeshParameters(n_m, 3, symmetry), comm)
    return _MESHES[key]


def _ramp(model, solver, levels):
    """Apex displacement and owned nodal displacements after each level; the level records."""
    apex, fields = [], []
    n_owned = model.V.dofmap.index_map.size_local * 3

    def on_level(rec):
        apex.append(model.apex_displacement_mm())
        fields.append(model.u.x.array[:n_owned].copy())

    records = ramp(levels, model.set_iop_mmHg, solver, on_level=on_level)
    return np.array(apex), np.array(fields), records


def _dr(model, **kw):
    predictor = kw.pop("predictor", True)
    kw.setdefault("rtol", RTOL)
    return RelaxationStepSolver(model, DynamicRelaxationOptions(**kw), predictor=predictor)


@pytest.fixture(scope="module")
def newton_healthy():
    model = CorneaModel(_mesh(26))
    return _ramp(model, NewtonSolver(model), LEVELS)


def _assert_agrees(apex, fields, ref):
    apex_n, fields_n, _ = ref
    assert len(apex) == len(apex_n) == len(LEVELS)
    assert np.all(apex_n > 0)
    apex_err = np.max(np.abs(apex - apex_n) / np.abs(apex_n))
    comm = MPI.COMM_WORLD
    scale = comm.allreduce(np.abs(fields_n).max(), op=MPI.MAX)
    field_err = comm.allreduce(np.abs(fields - fields_n).max(), op=MPI.MAX) / scale
    assert apex_err < 1e-5, apex_err
    assert field_err < 1e-4, field_err
    return apex_err, field_err


@pytest.mark.serial
@pytest.mark.parametrize("mass", [{}, {"mass": "block", "mass_scale": "lanczos"}],
                         ids=["gershgorin", "block-lanczos"])
def test_dr_matches_newton_on_healthy_inflation(newton_healthy, mass):
    """Every level: apex to 1e-5 relative, nodal field to 1e-4 of the largest displacement."""
    model = CorneaModel(_mesh(26))
    apex, fields, records = _ramp(model, _dr(model, **mass), LEVELS)
    _assert_agrees(apex, fields, newton_healthy)
    # each level in one solve, from the second level on from the predicted state
    assert all(r.substeps == 1 and r.cutbacks == 0 for r in records)
    assert [e["predicted"] for r in records for e in r.extra] == [False] + [True] * (len(LEVELS) - 1)


MULTIGRID = {"mass": "multigrid", "mass_scale": "lanczos"}


def test_multigrid_mass_matches_newton(newton_healthy):
    """The V-cycle mass with its defaults (the bound λ_max(BK) ≤ 1 with its margin θ = 1.2,
    Rayleigh damping, the automatic stiffness damping), serially and on 2 ranks (where GAMG
    aggregates per partition): every level agrees with Newton as the other masses do, each in
    one solve. Its M⁻¹K has κ ≈ 20 serially and ≈ 60 on 2 ranks (the column blocks': 675);
    on 2 ranks the first level shows the slow modes over-damped and β = 0.25 is switched on."""
    model = CorneaModel(_mesh(26))
    apex, fields, records = _ramp(model, _dr(model, mass="multigrid"), LEVELS)
    _assert_agrees(apex, fields, newton_healthy)
    assert all(r.substeps == 1 and r.cutbacks == 0 for r in records)
    for e in (e for r in records for e in r.extra):
        # M = c B⁻¹, c = safety (1 + 2β) θ Δt²/4: 1.1 · 1.2 / 4 without β, 1.3 · 1.5 · 1.2 / 4
        # with β = 0.25 (or heavier, where rule (a) saw stiffening)
        safety = 1.1 if e["stiffness_damping"] == 0 else 1.3 * (1 + 2 * e["stiffness_damping"])
        assert safety * BOUND_THETA / 4 * (1 - 1e-12) <= e["mass_scale"] < 1, e


def test_the_v_cycle_keeps_its_hierarchy_between_solves(newton_healthy, monkeypatch):
    """A solve starts with the tangent of its state on the finest level and GAMG's hierarchy of
    an earlier level, while the tangent's energy along the probe has changed less than 2-fold
    (multigrid_mass.py): most of the healthy ramp's levels keep it, at no cost in iterations
    against a full set-up at every level, and the answer is Newton's either way."""
    runs = {}
    for reuse in (multigrid_mass.HIERARCHY_REUSE, 1.0):  # 1.0: a full set-up at every level
        monkeypatch.setattr(multigrid_mass, "HIERARCHY_REUSE", reuse)
        model = CorneaModel(_mesh(26))
        solver = _dr(model, mass="multigrid")
        apex, fields, records = _ramp(model, solver, LEVELS)
        _assert_agrees(apex, fields, newton_healthy)
        runs[reuse] = (sum(r.iterations for r in records), solver.dr.fictitious_mass.hierarchy_reuses)
        solver.close()
    (kept_its, kept), (full_its, full) = runs.values()
    assert full == 0 and kept >= len(LEVELS) // 2, runs
    assert kept_its <= 1.1 * full_its, runs


def _beta_counts(newton_healthy, betas):
    """Iterations and the median Rayleigh ω₀Δt of the healthy ramp for each β (None: automatic)."""
    counts, omegas, switched = {}, {}, {}
    for beta in betas:
        model = CorneaModel(_mesh(26))
        apex, fields, records = _ramp(model, _dr(model, mass="multigrid", stiffness_damping=beta), LEVELS)
        _assert_agrees(apex, fields, newton_healthy)
        counts[beta] = sum(r.iterations for r in records)
        omegas[beta] = np.median([e["omega"] for r in records for e in r.extra])
        switched[beta] = any(e["stiffness_damping"] > 0 for r in records for e in r.extra)
    return counts, omegas, switched


def test_stiffness_damping_halves_the_v_cycle_iterations_at_the_stability_edge(newton_healthy, monkeypatch):
    """Without the margin (θ = 1: the mass puts the top of the spectrum at the stability edge)
    the Rayleigh quotient reads the top and Rayleigh damping over-damps the slow modes. With the
    top damped by β (given, or the automatic one) it finds the slowest mode: the healthy ramp
    takes 789 iterations instead of 1,301 serially (on GAMG's own coarse end, before 2026-12-22:
    1,043 instead of 2,091, 1,501 on 2 ranks), although the masses are (1 + 2β)·1.3/1.1 = 1.8x
    heavier. Both agree with Newton."""
    monkeypatch.setattr(multigrid_mass, "BOUND_THETA", 1.0)
    counts, omegas, _ = _beta_counts(newton_healthy, (0.0, 0.25, None))
    assert counts[0.25] < 0.75 * counts[0.0], counts
    assert counts[None] < 0.75 * counts[0.0], counts  # the automatic β, switched on at level 1
    # the Rayleigh ω₀Δt at the end of the levels: high in the spectrum without β (serially ~1.3–1.9;
    # ~0.7 on 2 ranks, where κ is larger), at its slow end with it
    assert omegas[0.25] < 0.5 * omegas[0.0] and omegas[0.25] < 0.5, omegas


def test_the_margin_keeps_the_rayleigh_quotient_at_the_slow_end(newton_healthy):
    """With θ = 1.2 the top of the spectrum sits below the stability edge, so serially the
    Rayleigh quotient reads the slow end without β: the automatic β stays off and the ramp takes
    617 iterations, against 1,043 with θ = 1 and β. On 2 ranks (κ ≈ 60) the slow modes are still
    over-damped at first and the automatic β switches on: 1,244 iterations against 1,501."""
    counts, omegas, switched = _beta_counts(newton_healthy, (None,))
    if MPI.COMM_WORLD.size == 1:
        assert not switched[None] and omegas[None] < 0.5 and counts[None] < 700, (counts, omegas)
    else:
        assert switched[None] and counts[None] < 1400, counts


@pytest.mark.serial
def test_multigrid_mass_with_spectral_damping_needs_few_iterations(newton_healthy):
    """Spectral damping (ω₀ from the Lanczos lowest Ritz value): ≤ 250 iterations per level,
    where the block mass takes 240–430 and Gershgorin's ~1,500. Serial only: on 2 ranks this
    combination stagnates or diverges even at 0.3 mmHg, an open defect
    (docs/dynamic-relaxation.md, "It fails under MPI")."""
    model = CorneaModel(_mesh(26))
    apex, fields, records = _ramp(model, _dr(model, damping="spectral", **MULTIGRID), LEVELS)
    _assert_agrees(apex, fields, newton_healthy)
    iterations = [r.iterations for r in records]
    assert max(iterations) <= 250, iterations


@pytest.mark.serial
def test_kinetic_damping_on_healthy_inflation(newton_healthy):
    model = CorneaModel(_mesh(26))
    solver = _dr(model, mass="block", mass_scale="lanczos", damping="kinetic")
    apex, fields, records = _ramp(model, solver, LEVELS)
    _assert_agrees(apex, fields, newton_healthy)
    assert all(e["kinetic_resets"] > 0 for r in records for e in r.extra)


# -- the paper's CFL mass ------------------------------------------------------------------------

def _power_lambda_max(K, m, free_mask, iterations=300):
    """A lower bound of λ_max(M⁻¹K) (M = diag m) by power iteration in the M inner product,
    started from a rough vector that is zero on the Dirichlet dofs (their trivial modes stay out)."""
    x = m.duplicate()
    rng = np.random.default_rng(1)
    x.setArray(np.where(free_mask, rng.choice([-1.0, 1.0], size=len(free_mask)), 0.0))
    y, w = x.duplicate(), x.duplicate()
    lam = 0.0
    for _ in range(iterations):
        w.pointwiseMult(m, x)
        x.scale(1.0 / np.sqrt(x.dot(w)))
        K.mult(x, y)
        lam = x.dot(y)  # Rayleigh quotient xᵀKx / xᵀMx with xᵀMx = 1
        x.pointwiseDivide(y, m)
    return lam


def _cfl_lambda_max(n_m, kind="coupled"):
    model = CorneaModel(_mesh(n_m), params=ModelParameters(kind=kind))
    K = model.create_matrix()
    x = model.create_vector()
    model.jacobian(x, K)  # at u = 0
    m = cfl_mass_vector(model, 1.0, "paper")
    free = np.ones(x.getLocalSize(), dtype=bool)
    free[model.bc_dofs[model.bc_dofs < len(free)]] = False
    return _power_lambda_max(K, m, free)


@pytest.mark.serial
def test_cfl_mass_is_unstable_on_the_healthy_mesh():
    """The paper's rule ρ_e = E_e Δt²/h_e² (h_e the shortest edge, E_e the ECM's P-wave modulus,
    no truss stiffness) makes DR diverge on the scene's mesh at the very first level, where the
    Gershgorin mass converges. The cause is not the trusses: Δt = h/c is the 1-D bar's limit,
    and the Q1 hexahedron's highest mode (all three directions at once) needs
    ω_max²Δt² ≈ (c Δt)² 4 Σ_i 1/h_i² ≤ 4. At N_M = 26 the in-plane edges (~0.4 mm) are no longer
    long against the thickness edges (0.19 mm), λ_max(M⁻¹K)Δt² ≈ 7 > 4 even for the matrix
    alone at u = 0 (and the trusses, ~0.06 N/mm against the matrix's K h ~ 1 N/mm at λ = 1,
    hardly change it). On the coarse N_M = 8 mesh the cells are flat (1.3 x 0.19 mm), the 1-D
    estimate is nearly right and the rule is stable (next test)."""
    lam_coupled = _cfl_lambda_max(26, "coupled")
    lam_ecm = _cfl_lambda_max(26, "ecm-only")
    assert lam_coupled > 4.0 and lam_ecm > 4.0, (lam_coupled, lam_ecm)  # lower bounds
    assert abs(lam_coupled / lam_ecm - 1) < 0.1  # the trusses hardly matter at u = 0

    for opts, ok in (({"mass": "cfl", "cfl_rule": "paper"}, False), ({"mass": "gershgorin"}, True)):
        model = CorneaModel(_mesh(26))
        model.set_iop_mmHg(LEVELS[0])
        res = _dr(model, predictor=False, **opts).solve_step()
        mass = opts["mass"]
        assert res.converged is ok, (mass, res.reason)
        if not ok:
            assert res.reason.startswith("diverged"), res.reason
            assert np.all(model.u.x.array == 0.0)  # the entry state is restored


@pytest.mark.serial
def test_cfl_mass_converges_on_a_coarse_mesh():
    """N_M = 8 (flat cells): the CFL rule is stable (λ_max Δt² < 4 by a dense eigensolve) and
    DR with it agrees with Newton, like the Gershgorin rule, over the scene's IOP range."""
    model = CorneaModel(_mesh(8))
    K = model.create_matrix()
    x = model.create_vector()
    model.jacobian(x, K)
    m = cfl_mass_vector(model, 1.0, "paper").getArray()
    ai, aj, av = K.getValuesCSR()
    dense = np.zeros((len(ai) - 1, len(ai) - 1))
    dense[np.repeat(np.arange(len(ai) - 1), np.diff(ai)), aj] = av
    free = np.setdiff1d(np.arange(len(m)), model.bc_dofs)
    s = 1.0 / np.sqrt(m[free])
    lam = np.linalg.eigvalsh(s[:, None] * dense[np.ix_(free, free)] * s[None, :])[-1]
    assert lam < 4.0, lam

    levels = [10.0, 20.0, 30.0]
    newton = CorneaModel(_mesh(8))
    apex_n, _, _ = _ramp(newton, NewtonSolver(newton), levels)
    for opts in ({"mass": "cfl", "cfl_rule": "paper"}, {"mass": "gershgorin"}):
        model = CorneaModel(_mesh(8))
        apex, _, _ = _ramp(model, _dr(model, **opts), levels)
        np.testing.assert_allclose(apex, apex_n, rtol=1e-5)


@pytest.mark.serial
def test_3d_cfl_mass_converges_on_the_healthy_mesh(newton_healthy):
    """The 3-D CFL rule (rho = E dt^2 sum_i 1/h_i^2, the default) is stable where the paper's
    1-D rule is not, and agrees with Newton on the scene's first levels."""
    model = CorneaModel(_mesh(26))
    levels = LEVELS[:2]
    apex, _, _ = _ramp(model, _dr(model, mass="cfl", mass_refresh="never"), levels)
    np.testing.assert_allclose(apex, newton_healthy[0][:2], rtol=1e-5)


# -- serial = parallel ------------------------------------------------------------------------------

@pytest.mark.parametrize("mass", [{}, {"mass": "block", "mass_scale": "lanczos"}],
                         ids=["gershgorin", "block-lanczos"])
def test_dr_serial_equals_parallel(mass):
    """The distributed solve (COMM_WORLD) and a COMM_SELF one in the same process agree to 1e-8.
    Both masses are independent of the partition (a node column split between ranks is still
    one block: its home rank gathers and inverts it), so the iterates are the same up to
    round-off and rtol = 1e-8 suffices."""
    levels = (5.0, 10.0, 15.0)
    out = {}
    for name, comm in (("world", MPI.COMM_WORLD), ("self", MPI.COMM_SELF)):
        model = CorneaModel(_mesh(8, "full", comm))
        solver = _dr(model, **mass)
        apex, _, records = _ramp(model, solver, levels)
        out[name] = apex, [r.iterations for r in records], solver.dr.fictitious_mass.blocks
    assert np.all(out["self"][0] > 0)
    np.testing.assert_allclose(out["world"][0], out["self"][0], rtol=1e-8)
    assert all(abs(a - b) <= 1 for a, b in zip(out["world"][1], out["self"][1]))
    blocks = out["world"][2]
    if blocks is not None and MPI.COMM_WORLD.size > 1:  # the partition does split columns
        assert MPI.COMM_WORLD.allreduce(int(blocks.tb_split.sum())) > 0


# -- the load-step predictor -------------------------------------------------------------------------

class _FakeModel:
    """The one part of the solver protocol the predictor reads: the load parameter."""

    def __init__(self):
        self.load_parameter = 0.0


def test_linear_predictor_extrapolates_the_load_path():
    model = _FakeModel()
    pred = LinearPredictor(model)
    direction = np.arange(1.0, 6.0)
    x = PETSc.Vec().createSeq(5, comm=PETSc.COMM_SELF)
    x.set(0.0)

    def converge(p):  # a linear "solution" u(p) = p * direction
        model.load_parameter = p
        x.setArray(p * direction)
        pred.accept(x)

    model.load_parameter = 2.0
    assert not pred.predict(x)  # the first step: only the unloaded state u = 0 at p = 0
    converge(2.0)
    model.load_parameter = 5.0
    assert pred.predict(x)  # from (0, 0) and (2, u(2))
    np.testing.assert_allclose(x.getArray(), 5.0 * direction, rtol=1e-14)
    converge(5.0)
    model.load_parameter = 5.5
    assert pred.predict(x)  # a cut-back (smaller) increment
    np.testing.assert_allclose(x.getArray(), 5.5 * direction, rtol=1e-14)
    x.setArray(5.0 * direction)  # the step failed: the adapter restored u_n
    model.load_parameter = 6.0
    assert pred.predict(x)
    np.testing.assert_allclose(x.getArray(), 6.0 * direction, rtol=1e-14)
    # a state that is not the last converged one (set by the caller) resets the history
    x.setArray(np.ones(5))
    assert not pred.predict(x)
    np.testing.assert_array_equal(x.getArray(), np.ones(5))
    off = LinearPredictor(model, enabled=False)
    x.set(0.0)
    assert not off.predict(x)
