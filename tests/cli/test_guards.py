"""The command line refuses, with exit status 2, one line on stderr and nothing written: an
empty scene file, and a mesh too large for the machine's memory (before allocating it)."""

import time
from pathlib import Path

import pytest

from _cli import ROOT, cornea

pytestmark = pytest.mark.serial  # subprocesses of the whole CLI: one set is enough
DEMOS = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "demos").glob("*.toml"))
SMALL_LIMIT = {"CORNEA_MEMORY_LIMIT_GIB": "0.01"}


def assert_refused(proc, *fragments):
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("cornea: error: "), proc.stderr
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


@pytest.mark.parametrize("text", ["", "# a scene, one day\n\n# [mesh]\n   \n"])
@pytest.mark.parametrize("command", ["check", "run"])
def test_empty_scene_file_is_refused(text, command, tmp_path):
    scene = tmp_path / "empty.toml"
    scene.write_text(text)
    outdir = tmp_path / "out"
    extra = ["-o", str(outdir), "--quiet", "--set", "loading.steps=1"] if command == "run" else []
    line = assert_refused(cornea(command, str(scene), *extra), str(scene), "the scene file is empty")
    assert "[loading]" in line
    assert not outdir.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["empty.toml"]


def test_huge_mesh_is_refused_before_allocating_it(tmp_path):
    start = time.monotonic()
    proc = cornea("mesh", "--n-meridian", "100000000", "--n-layers", "3", "-o", str(tmp_path / "m.msh"))
    elapsed = time.monotonic() - start
    line = assert_refused(proc, "mesh: N_M=100000000, N_L=3 (full) needs about ", "GiB available")
    assert "e+" in line.split("needs about ")[1].split()[0]  # ~1e10 GiB, not a small figure
    assert elapsed < 30 and not (tmp_path / "m.msh").exists()


def test_small_mesh_within_the_limit_is_built():
    proc = cornea("mesh", "--n-meridian", "8", "--n-layers", "3", "--json")
    assert proc.returncode == 0 and '"nodes": 324' in proc.stdout, proc.stderr
    assert_refused(cornea("mesh", "--n-meridian", "8", "--n-layers", "3", env=SMALL_LIMIT), "0.01 GiB available")


def test_memory_limit_refuses_check_with_the_estimate():
    line = assert_refused(cornea("check", "demos/healthy-inflation.toml", env=SMALL_LIMIT),
                          "mesh: N_M=26, N_L=3 (quarter) needs about ", "more than the 0.01 GiB available")
    estimate = float(line.split("needs about ")[1].split()[0])
    assert 0.1 < estimate < 1.0
    assert_refused(cornea("check", "demos/healthy-inflation.toml", env={"CORNEA_MEMORY_LIMIT_GIB": "plenty"}),
                   "CORNEA_MEMORY_LIMIT_GIB")


@pytest.mark.parametrize("command, args", [
    ("run", ["--quiet"]),
    ("unload", ["--quiet"]),
    ("calibrate", ["--data", "no-such-curve.csv", "--fit", "k1"]),  # refused before reading it
    ("export", []),
])
def test_memory_limit_refuses_every_scene_command_before_writing(command, args, tmp_path):
    out = tmp_path / ("model.npz" if command == "export" else "out")
    proc = cornea(command, "demos/healthy-inflation.toml", "-o", str(out), *args, env=SMALL_LIMIT)
    assert_refused(proc, "mesh: N_M=26, N_L=3 (quarter) needs about ", "0.01 GiB available")
    assert not out.exists()


@pytest.mark.parametrize("demo", DEMOS)
def test_check_prints_the_memory_estimate_of_every_demo(demo):
    proc = cornea("check", demo, env={"CORNEA_MEMORY_LIMIT_GIB": "22.1"})
    assert proc.returncode == 0, proc.stderr
    line = proc.stdout.strip()
    assert line.startswith(f"{demo}: valid (") and line.endswith(" GiB of 22.1 GiB)"), line
    estimate = float(line.split("memory ~")[1].split()[0])
    assert 0.05 < estimate < 22.1


def test_demos_exist():
    assert len(DEMOS) >= 5 and all(Path(ROOT / d).is_file() for d in DEMOS)
