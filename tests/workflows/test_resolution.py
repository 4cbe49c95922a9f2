"""mesh.resolution = "auto": the chosen mesh meets the stated accuracy, and it is refused where
it has no meaning (coupled model, reference nodes, both auto and an explicit size)."""

import numpy as np
import pytest
import tomllib
from mpi4py import MPI

from cornea_fenicsx.cli import main
from cornea_fenicsx.errors import InputError
from cornea_fenicsx.workflows.factories import build_model, make_solver
from cornea_fenicsx.analysis.resolution import MAX_N_LAYERS, MAX_N_MERIDIAN, choose, error_models, node_count
from cornea_fenicsx.workflows.scene_io import load_scene, scene_to_toml
from cornea_fenicsx.solvers.stepping import ramp

ECM = "demos/ecm-only.toml"  # resolution auto, target 0.5 %


def _apex_at_15(overrides):
    scene = load_scene(ECM, overrides + ['mesh.symmetry="quarter"', "loading.iop_mmHg=[7.5, 15.0]"])
    model = build_model(scene, MPI.COMM_WORLD)
    ramp(scene.loading.levels(), model.set_iop_mmHg, make_solver(scene, model))
    return model.apex_displacement_mm(), scene.resolved_mesh


@pytest.mark.parametrize("kind, element", sorted(error_models()))
def test_tighter_targets_need_finer_meshes(kind, element):
    levels, ((m_min, _), (l_min, _)) = error_models()[kind, element]
    coarsest = max(lv.relative_error(m_min, l_min) for lv in levels)
    finest = max(lv.relative_error(MAX_N_MERIDIAN, MAX_N_LAYERS) for lv in levels)
    targets = np.geomspace(coarsest, 1.05 * finest, 5)
    choices = [choose(kind, element, t) for t in targets]
    costs = [node_count(c.n_meridian, c.n_layers, element) for c in choices]
    assert costs == sorted(costs) and costs[0] < costs[-1]
    assert (choices[0].n_meridian, choices[0].n_layers) == (m_min, l_min)
    for c, t in zip(choices, targets):
        assert c.predicted_error <= t and c.n_meridian % 2 == 0 and c.n_layers % 2 == 1
    with pytest.raises(InputError, match="mesh.target_error"):
        choose(kind, element, 0.9 * finest)


@pytest.mark.slow
@pytest.mark.serial
def test_auto_mesh_meets_its_target_against_a_finer_mesh():
    """ecm-only at 15 mmHg: the mesh chosen for 1 % is within 1 % of the one chosen for 0.2 %."""
    coarse, coarse_mesh = _apex_at_15(["mesh.target_error=0.01"])
    fine, fine_mesh = _apex_at_15(["mesh.target_error=0.002"])
    assert coarse_mesh.n_meridian < fine_mesh.n_meridian
    assert abs(coarse - fine) / fine <= 0.01 + 0.002


def test_scene_with_auto_resolution_round_trips(tmp_path):
    scene = load_scene(ECM)
    text = scene_to_toml(scene)
    assert "n_meridian" not in tomllib.loads(text)["mesh"]
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert load_scene(again).resolved_mesh == scene.resolved_mesh
    assert scene.resolved_mesh.resolution == "manual"


@pytest.mark.parametrize("overrides, key", [
    (["mesh.n_meridian=30"], "mesh.n_meridian"),
    (['mesh.resolution="fine"'], "mesh.resolution"),
    (["mesh.target_error=0.0"], "mesh.target_error"),
    (["mesh.target_error=1e-4"], "mesh.target_error"),              # below what the element reaches
    (['model.kind="coupled"'], "mesh.resolution"),                   # f-bar is the coupled model's physics
    (['model.element="q1"'], "mesh.resolution"),                     # no error model for locking q1
    (['mesh.resolution="manual"', "mesh.n_meridian=30"], None),      # manual: fine
])
def test_resolution_keys_are_validated(overrides, key, capsys):
    rc = main(["check", ECM, *[a for o in overrides for a in ("--set", o)]])
    err = capsys.readouterr().err.strip().splitlines()
    if key is None:
        assert rc == 0
    else:
        assert rc == 2 and len(err) == 1 and key in err[0], err


def test_check_says_what_auto_chose(capsys):
    assert main(["check", ECM]) == 0
    c = choose("ecm-only", "q1-sri", 0.005)
    assert f"N_M={c.n_meridian}, N_L={c.n_layers} (resolution auto" in capsys.readouterr().out


def test_run_reports_the_chosen_mesh(tmp_path):
    out = f"{MPI.COMM_WORLD.bcast(str(tmp_path), root=0)}/run"  # one directory for all ranks
    argv = ["run", ECM, "-o", out, "--quiet", "--set", "mesh.target_error=0.01", "--set", "loading.iop_mmHg=[2.0]",
            "--set", "output.fields=false", "--set", "output.plots=false", "--set", "output.clinical=false"]
    assert main(argv) == 0
    if MPI.COMM_WORLD.rank == 0:
        import json
        with open(f"{out}/summary.json") as fh:
            summary = json.load(fh)
        res, c = summary["mesh"]["resolution"], choose("ecm-only", "q1-sri", 0.01)
        assert (res["n_meridian"], res["n_layers"], res["requested"]) == (c.n_meridian, c.n_layers, "auto")
        quarter_nodes = (c.n_meridian // 2 + 1) ** 2 * (c.n_layers + 1)  # symmetry auto -> quarter
        assert summary["mesh"]["nodes"] == quarter_nodes and summary["mesh"]["dofs"] == 3 * quarter_nodes


def test_unloaded_scene_fixes_the_auto_mesh(tmp_path):
    """cornea unload on an 'auto' scene: its unloaded scene names the chosen mesh explicitly
    (a nodes file is for one grid), and it loads."""
    from cornea_fenicsx.geometry.grid import build_grid
    from cornea_fenicsx.results.files import write_reference_nodes
    from cornea_fenicsx.workflows.unload_outputs import unloaded_scene

    scene = load_scene(ECM)
    mesh = scene.resolved_mesh
    nodes = tmp_path / "nodes.npz"  # (tmp_path is per rank: every rank writes its own)
    write_reference_nodes(nodes, build_grid(scene.geometry, mesh).nodes, mesh)
    unloaded = unloaded_scene(scene, nodes)
    assert unloaded.mesh.resolution == "manual" and unloaded.resolved_mesh.n_meridian == mesh.n_meridian
    assert (unloaded.mesh.n_layers, unloaded.mesh.symmetry) == (mesh.n_layers, mesh.symmetry)
