"""Scenes: validation (exit 2, one line naming the key), overrides, round trip."""

import pytest

from cornea_fenicsx.cli import main
from cornea_fenicsx.workflows.scene import Scene
from cornea_fenicsx.workflows.schema import build
from cornea_fenicsx.workflows.scene_io import load_scene, scene_to_toml
import tomllib

DEMO = "demos/healthy-inflation.toml"

INVALID = [
    ("[mesh]\nn_layers = 4\n", "mesh.n_layers"),
    ('[mesh]\nn_meridian = "26"\n', "mesh.n_meridian"),
    ('[mesh]\nsymmetry = "octant"\n', "mesh.symmetry"),
    ("[mesh]\nn_meridian = 25\nsymmetry = \"quarter\"\n", "mesh.symmetry"),
    ("[mesh]\nfoo = 1\n", "mesh.foo"),
    ("[meshes]\nn_layers = 3\n", "meshes"),
    ("[materials.collagen]\nk1_MPa = -1.0\n", "materials.collagen.k1_MPa"),
    ("[materials.crosslink]\na = 0\n", "materials.crosslink.a"),
    ("[materials.matrix]\nbulk_MPa = nan\n", "materials.matrix.bulk_MPa"),
    ("[loading]\niop_max_mmHg = 0\n", "loading.iop_max_mmHg"),
    ('[loading]\nlimbus = "glued"\n', "loading.limbus"),
    ("[loading]\niop_mmHg = [10, 5]\n", "loading.iop_mmHg"),
    ("[loading]\nsteps = 1.5\n", "loading.steps"),
    ("[geometry]\ncentral_thickness_mm = -0.5\n", "geometry.central_thickness_mm"),
    ("[geometry]\ndiameter_mm = 14.0\n", "geometry.diameter_mm"),
    ('[model]\nkind = "fluid"\n', "model.kind"),
    ('[solver]\nmethod = "gauss-seidel"\n', "solver.method"),
    ("[solver.newton]\nrtol = 2.0\n", "solver.newton.rtol"),
    ('[solver.dynamic_relaxation]\nmass = "heavy"\n', "solver.dynamic_relaxation.mass"),
    # the two-grid mass's coarse grid N_M / 2 = 13 cannot be a quarter model
    ('[mesh]\nn_meridian = 26\n[solver]\nmethod = "dynamic-relaxation"\n[solver.dynamic_relaxation]\n'
     'mass = "two-grid"\n', "mesh.n_meridian"),
    ('[model]\nkind = "ecm-only"\nelement = "q2"\n[solver]\nmethod = "dynamic-relaxation"\n'
     '[solver.dynamic_relaxation]\nmass = "two-grid"\n', "solver.dynamic_relaxation.mass"),
    ('[output]\nfields = "yes"\n', "output.fields"),
    ("[mesh\nn_layers = 3\n", "not valid TOML"),
    ("[geometry]\ndiameter_mm = 1" + "0" * 400 + "\n", "geometry.diameter_mm"),  # beyond the float range
]


@pytest.mark.parametrize("text, key", INVALID)
@pytest.mark.parametrize("command", ["check", "run"])
def test_invalid_scene_exits_2_naming_the_key(text, key, command, tmp_path, capsys):
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    outdir = tmp_path / "out"
    argv = [command, str(scene)] + (["-o", str(outdir), "--quiet"] if command == "run" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err
    assert not outdir.exists()


@pytest.mark.parametrize("override, key", [("mesh.n_layers=2", "mesh.n_layers"),
                                           ("solver.method=magic", "solver.method"),
                                           ("mesh.nope=1", "mesh.nope"),
                                           ("nonsense", "--set")])
def test_invalid_override_exits_2(override, key, capsys):
    assert main(["check", DEMO, "--set", override]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]


def test_demo_scene_is_the_papers_calibration_case():
    s = load_scene(DEMO)
    assert (s.mesh.n_meridian, s.mesh.n_layers, s.mesh.symmetry) == (26, 3, "auto")
    assert s.resolved_mesh.symmetry == "quarter"  # the paper's cornea, solved on the quarter it allows
    assert s.loading.limbus == "clamped" and s.loading.levels()[-1] == 30.0 and len(s.loading.levels()) >= 10
    assert (s.materials.collagen.k1_MPa, s.materials.crosslink.epsilon_MPa, s.materials.matrix.bulk_MPa) == (1.8, 0.01, 5.0)


def test_overrides_and_round_trip():
    s = load_scene(DEMO, ["mesh.n_meridian=20", "solver.newton.linear_solver=\"gmres-gamg\"",
                          "loading.iop_mmHg=[5, 10.5]", "solver.newton.petsc_options={snes_monitor = \"\"}"])
    assert s.mesh.n_meridian == 20 and s.solver.newton.linear_solver == "gmres-gamg"
    assert s.loading.levels() == [5.0, 10.5]
    again = build(Scene, tomllib.loads(scene_to_toml(s)))
    assert again == s
