"""The scene layer's guards: an empty scene file is refused, and so is a mesh whose predicted
peak memory exceeds the machine's (workflows/memory.py), before anything is allocated and
without loading dolfinx or PETSc."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.workflows import memory
from cornea_fenicsx.workflows.commands import check
from cornea_fenicsx.workflows.scene_io import load_scene

DEMO = "demos/healthy-inflation.toml"
GIB = 2**30


def gib(n_meridian, n_layers=3, symmetry="full", kind="coupled", element="q1", solver="lu", ranks=1):
    size = memory.mesh_size(n_meridian, n_layers, symmetry, kind, element)
    return memory.estimate_bytes(size, element, solver, ranks) / GIB


# --- empty scene files ----------------------------------------------------------------------


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n\n   # and another\n", "  \t\n"])
def test_empty_scene_file_is_refused_naming_the_file(text, tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text(text)
    for overrides in ([], ["mesh.n_meridian=20"]):  # overrides do not make an empty file a scene
        with pytest.raises(InputError) as err:
            load_scene(path, overrides)
        assert err.value.field == str(path) and "empty" in err.value.allowed
        assert "\n" not in str(err.value)


def test_one_empty_section_is_the_default_scene(tmp_path, scene_factory):
    _, scene = scene_factory()  # the fixture's default text
    path = tmp_path / "one.toml"
    path.write_text("# defaults\n[loading]\n")
    assert load_scene(path) == scene and scene.mesh.n_meridian == 26


# --- the estimate ---------------------------------------------------------------------------


def test_node_and_dof_counts_match_the_grid_formula():
    from cornea_fenicsx.geometry.grid import MeshParameters
    from cornea_fenicsx.geometry.reference_nodes import expected_node_count

    for sym in ("full", "half", "quarter"):
        size = memory.mesh_size(26, 3, sym, "coupled", "q1")
        assert size.nodes == expected_node_count(MeshParameters(26, 3, sym)) and size.dofs == 3 * size.nodes
    q2 = memory.mesh_size(26, 3, "full", "ecm-only", "q2")
    assert q2.nodes == 53 * 53 * 7 and q2.trusses == 0
    assert memory.mesh_size(26, 3, "quarter").nodes == 14 * 14 * 4
    assert memory.mesh_size(26, 3, "full").trusses == 16 * 26 * 26 * 3


@pytest.mark.parametrize("solver", ["lu", "gmres-gamg", "dynamic-relaxation"])
def test_estimate_grows_with_the_mesh(solver):
    sizes = [gib(n, solver=solver) for n in (8, 26, 52, 100, 200, 1000)]
    assert all(b > a for a, b in zip(sizes, sizes[1:])), sizes
    assert gib(52, 5, solver=solver) > gib(52, 3, solver=solver)
    assert gib(1000, solver=solver) > 20 * gib(200, solver=solver)  # ~ N_M^2 (LU: faster)


@pytest.mark.parametrize("solver", ["lu", "gmres-gamg", "dynamic-relaxation"])
def test_symmetric_parts_need_about_a_half_and_a_quarter(solver):
    full, half, quarter = (gib(400, symmetry=s, solver=solver) for s in ("full", "half", "quarter"))
    # (LU a little more: its fill per dof also shrinks with the side of the part)
    assert 3.5 < full / quarter < 5.0 and 1.8 < full / half < 2.4, (full, half, quarter)


def test_solvers_and_elements_order_as_measured():
    assert gib(110, solver="lu") > gib(110, solver="gmres-gamg")
    assert gib(40, kind="ecm-only", element="q2") > gib(80, kind="ecm-only", element="q1")
    assert gib(80, ranks=2) > gib(80, ranks=1)  # a second rank's interpreter and halo


# peak resident set sizes: docs/performance.md's scale runs (quarter, N_L = 5: 254,898 and
# 1,011,042 dofs), and `/usr/bin/time -v cornea run ... --set loading.steps=1` (no outputs)
# on this machine when memory.py was fitted; (N_M, N_L, symmetry, kind, element), solver, ranks
MEASURED = [
    # coupled rows measured again on 2026-12-20, after the chunked truss tangent
    ((236, 5, "quarter"), "lu", 1, 3.518),
    ((236, 5, "quarter"), "lu", 2, 2 * 2.026),
    ((236, 5, "quarter"), "gmres-gamg", 1, 1.012),
    ((236, 5, "quarter"), "gmres-gamg", 2, 2 * 0.848),
    ((472, 5, "quarter"), "gmres-gamg", 1, 3.833),
    ((26, 3, "full"), "lu", 1, 0.211),
    ((110, 3, "full"), "lu", 1, 1.595),
    ((110, 3, "full"), "gmres-gamg", 1, 0.583),
    ((80, 3, "full"), "dynamic-relaxation", 1, 0.568),   # the default (Gershgorin) mass
    ((110, 3, "full"), "dynamic-relaxation", 1, 0.693),
    ((160, 3, "quarter"), "lu", 1, 1.007),       # the dofs of full N_M = 80: the same peak
    ((120, 5, "quarter"), "lu", 1, 1.018),
    ((80, 3, "full"), "lu", 2, 2 * 0.634),       # mpirun -n 2: the larger rank's peak, twice
    # no trusses: untouched by that change, the figures of the first fit
    ((80, 3, "full", "ecm-only"), "lu", 1, 0.785),
    ((80, 3, "full", "ecm-only"), "gmres-gamg", 1, 0.350),
    ((80, 3, "full", "variance-based"), "lu", 1, 0.790),
    ((52, 3, "full", "ecm-only", "q2"), "lu", 1, 3.72),
]


@pytest.mark.parametrize("args, solver, ranks, measured_gib", MEASURED)
def test_estimate_is_conservative_but_not_silly(args, solver, ranks, measured_gib):
    estimate = gib(*args, solver=solver, ranks=ranks)
    assert measured_gib <= estimate <= 1.5 * measured_gib, estimate


def test_documented_runs_have_the_documented_dofs():
    assert memory.mesh_size(236, 5, "quarter").dofs == 254_898
    assert memory.mesh_size(472, 5, "quarter").dofs == 1_011_042


# --- the limit and the guard ----------------------------------------------------------------


def test_limit_comes_from_the_environment_override(monkeypatch):
    monkeypatch.setenv(memory.LIMIT_ENV, "2.5")
    assert memory.available_bytes() == 2.5 * GIB
    monkeypatch.setenv(memory.LIMIT_ENV, "inf")
    assert memory.available_bytes() == float("inf")
    for bad in ("0", "-1", "lots", "nan"):
        monkeypatch.setenv(memory.LIMIT_ENV, bad)
        with pytest.raises(InputError) as err:
            memory.available_bytes()
        assert err.value.field == memory.LIMIT_ENV
    monkeypatch.delenv(memory.LIMIT_ENV)
    assert 0 < memory.available_bytes() < float("inf")  # /proc/meminfo on Linux


def test_too_large_a_scene_is_refused_with_estimate_and_limit(monkeypatch):
    monkeypatch.setenv(memory.LIMIT_ENV, "0.01")
    with pytest.raises(InputError) as err:
        check(DEMO, [])
    msg = str(err.value)
    assert msg.startswith("mesh: N_M=26, N_L=3 (quarter) needs about ") and "0.01 GiB available" in msg
    monkeypatch.setenv(memory.LIMIT_ENV, "64")
    huge = ["mesh.n_meridian=100000000", 'mesh.symmetry="full"']
    with pytest.raises(InputError, match=r"needs about [0-9.e+]+ GiB, more than the 64 GiB"):
        check(DEMO, huge)
    monkeypatch.setenv(memory.LIMIT_ENV, "inf")  # everything fits: 'auto' goes by size, to GMRES + GAMG
    line = check(DEMO, huge)
    assert "newton + gmres-gamg (auto: " in line
    assert line.endswith("memory ~" + memory.gib_text(gib(100000000, solver="gmres-gamg") * GIB) + " GiB)")


def test_check_line_gives_the_estimate(monkeypatch):
    monkeypatch.setenv(memory.LIMIT_ENV, "22.1")
    line = check(DEMO, [])
    assert line.startswith(f"{DEMO}: valid (coupled, N_M=26, N_L=3, symmetry auto -> quarter, newton + direct "
                           "(auto: 2,352 dofs, and the direct solver's ~")
    assert line.endswith(" GiB of 22.1 GiB)")
    quarter = check(DEMO, ['mesh.symmetry="quarter"', 'solver.newton.linear_solver="gmres-gamg"'])
    assert float(quarter.split("memory ~")[1].split()[0]) < float(line.split("memory ~")[1].split()[0])


@pytest.mark.serial
def test_check_loads_neither_petsc_nor_dolfinx():
    code = ("import sys, json\n"
            "from cornea_fenicsx.workflows.commands import check\n"
            "for demo in ('demos/healthy-inflation.toml', 'demos/ecm-only.toml', 'demos/keratoconus-vb.toml'):\n"
            "    check(demo, [])\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('petsc4py', 'dolfinx'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
