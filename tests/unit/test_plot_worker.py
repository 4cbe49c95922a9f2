"""Figures drawn in a worker process (results/plot_worker.py): the same files as drawn in line,
also when forked drawers share a batch; no MPI in the worker; a failing figure reported; an
aborted run leaving no worker behind."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from cornea_fenicsx.results.plot_worker import (WORKER_ENV, WORKERS_ENV, PlotFailure, Plotter,
                                                drawing_processes, share_out)

STEPS = [{"iop_mmHg": p, "apex_displacement_mm": 0.01 * p ** 0.8} for p in (5.0, 10.0, 15.0)]
NAMES = ("background.png", "a.png", "b.png", "c.png")


def _draw(plotter, outdir, parallel):
    plotter.submit("plot_iop_apex", outdir / "background.png", STEPS, "drawn during the solve")
    plotter.submit_batch([("plot_iop_apex", (outdir / name, STEPS[:k + 1], name), 1.0)
                          for k, name in enumerate(NAMES[1:])], parallel=parallel)
    plotter.close()


@pytest.mark.serial
def test_the_worker_writes_the_figures_drawn_in_line_byte_for_byte(tmp_path):
    _draw(Plotter(worker=False), tmp_path / "inline", 1)
    for parallel in (1, 2, 3):
        _draw(Plotter(), tmp_path / f"p{parallel}", parallel)
    for name in NAMES:
        inline = (tmp_path / "inline" / name).read_bytes()
        assert inline[:8] == b"\x89PNG\r\n\x1a\n"
        for parallel in (1, 2, 3):
            assert (tmp_path / f"p{parallel}" / name).read_bytes() == inline, (name, parallel)


def _draw_beside(plotter, outdir):
    """A run's end: the line plots beside the worker, then the batch it draws itself."""
    jobs = [("plot_iop_apex", (outdir / name, STEPS[:k + 1], name), 1.0) for k, name in enumerate(NAMES)]
    plotter.submit_beside(jobs[:2])
    plotter.submit_batch(jobs[2:], parallel=1)
    plotter.close()


@pytest.mark.serial
@pytest.mark.parametrize("partner", [False, True])  # beside: in the partner, or a child forked for it
def test_figures_drawn_beside_the_worker_are_written_by_close_and_match_in_line(tmp_path, partner):
    _draw_beside(Plotter(worker=False), tmp_path / "inline")
    plotter = Plotter(partner=partner)
    plotter.warm_up()  # (the partner's warm-up, as in a run)
    _draw_beside(plotter, tmp_path / "beside")
    for name in NAMES:
        assert (tmp_path / "beside" / name).read_bytes() == (tmp_path / "inline" / name).read_bytes(), name


@pytest.mark.serial
@pytest.mark.parametrize("partner", [False, True])
def test_a_figure_that_fails_beside_the_worker_is_reported(tmp_path, partner):
    plotter = Plotter(partner=partner)
    plotter.submit_beside([("plot_iop_apex", (tmp_path / "bad.png", [{"iop_mmHg": 1.0}], "t"), 1.0)])
    plotter.submit_batch([("plot_iop_apex", (tmp_path / "good.png", STEPS, "t"), 1.0)])
    with pytest.raises(PlotFailure, match="KeyError: 'apex_displacement_mm'"):
        plotter.close()
    assert (tmp_path / "good.png").exists() and not (tmp_path / "bad.png").exists()


@pytest.mark.serial
@pytest.mark.parametrize("parallel", [1, 2])
def test_a_figure_that_fails_is_reported_with_its_error(tmp_path, parallel):
    plotter = Plotter()
    plotter.submit_batch([("plot_iop_apex", (tmp_path / "good.png", STEPS, "t"), 1.0),
                          ("plot_iop_apex", (tmp_path / "bad.png", [{"iop_mmHg": 1.0}], "t"), 1.0)],
                         parallel=parallel)
    with pytest.raises(PlotFailure, match="KeyError: 'apex_displacement_mm'"):
        plotter.close()
    assert (tmp_path / "good.png").exists() and not (tmp_path / "bad.png").exists()


@pytest.mark.serial
def test_abort_stops_the_worker_and_its_partner(tmp_path):
    plotter = Plotter(partner=True)
    process = plotter._worker.process
    plotter.submit("plot_iop_apex", tmp_path / "x.png", STEPS, "t")
    plotter.submit_beside([("plot_iop_apex", (tmp_path / "y.png", STEPS, "t"), 1.0)])
    time.sleep(1.0)  # the partner is forked once the worker has imported matplotlib
    group = os.getpgid(process.pid)
    plotter.abort()
    assert process.poll() is not None
    with pytest.raises(ProcessLookupError):  # nothing of the worker's process group is left
        for _ in range(50):
            os.killpg(group, 0)
            time.sleep(0.1)


@pytest.mark.serial  # its interpreter initialises MPI: not from under mpirun's ranks
def test_a_dead_worker_does_not_kill_the_run():
    """After dolfinx is loaded (PETSc resets SIGPIPE), jobs sent to a worker that has died raise
    in close() instead of killing the process with SIGPIPE."""
    code = ("import os, signal, time, cornea_fenicsx, dolfinx\n"
            "from cornea_fenicsx.results.plot_worker import Plotter, PlotFailure\n"
            "p = Plotter()\n"
            "os.kill(p._worker.process.pid, signal.SIGKILL); p._worker.process.wait()\n"
            "for k in range(50): p.submit('plot_iop_apex', '/nonexistent/x.png', [], 't')\n"
            "time.sleep(0.2)\n"
            "try:\n    p.close()\nexcept PlotFailure as err:\n    print('reported:', err)\n"
            "print('alive')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip().endswith("alive"), (out.returncode, out.stderr[-500:])
    assert "reported: a figure could not be drawn" in out.stdout


def test_a_worker_is_no_mpi_process():
    """The worker's interpreter loads the figure code without the package's MPI bootstrap, so
    it never initialises MPI (and is safe to fork, and beside mpirun's ranks)."""
    code = ("import sys, cornea_fenicsx.results.plots, matplotlib.figure; "
            "print(sorted(m for m in ('mpi4py', 'petsc4py', 'dolfinx', 'dolfinx_solver') if m in sys.modules))")
    env = {**os.environ, WORKER_ENV: "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_jobs_are_shared_out_with_the_least_largest_share():
    # a run's last figures (costs of the maps and line plots): the longest-first rule would
    # give 3.7 + 3.0; the best split is 3.4 + 3.3
    jobs = [("map", (kind,), c) for kind, c in (("axial", 1.6), ("tangential", 1.7), ("pachymetry", 1.4))]
    jobs += [("line", (k,), 1.0) for k in range(2)]
    parts = share_out(jobs, 2)
    assert sorted(round(sum(j[2] for j in part), 6) for part in parts) == [3.3, 3.4]
    assert sorted(j for part in parts for j in part) == sorted(jobs)


def test_jobs_are_shared_out_by_cost_longest_first():
    jobs = [("map", (k,), 2.0) for k in range(3)] + [("line", (k,), 1.0) for k in range(2)]
    parts = share_out(jobs, 2)
    assert sorted(sum(j[2] for j in part) for part in parts) == [4.0, 4.0]
    assert sorted(j for part in parts for j in part) == sorted(jobs)
    assert all(part == sorted(part, key=jobs.index) for part in parts)  # each in submission order
    assert share_out(jobs[:1], 3) == [jobs[:1]]  # no empty shares


def test_drawing_processes_leave_the_other_ranks_their_cores(monkeypatch):
    monkeypatch.delenv(WORKERS_ENV, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert drawing_processes(1) == 2 and drawing_processes(2) == 1 and drawing_processes(4) == 1
    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    assert drawing_processes(1) == 4
    monkeypatch.setenv(WORKERS_ENV, "0")
    assert drawing_processes(1) == 0


@pytest.mark.serial
def test_without_a_worker_process_the_figures_are_drawn_in_line(tmp_path, monkeypatch):
    def no_process(*args, **kwargs):
        raise OSError("Resource temporarily unavailable")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    plotter = Plotter()
    assert plotter._worker is None
    _draw(plotter, tmp_path, 2)
    assert all((tmp_path / name).stat().st_size > 0 for name in NAMES)


def _clinical_maps(plotter, outdir, grid, displacement, overlap=True):
    """A run's clinical state and its maps: the power maps in the worker, pachymetry beside it."""
    from cornea_fenicsx.results.plot_worker import RESULT

    outdir.mkdir()
    own = [("plot_clinical_maps", (outdir, "final", RESULT, ("axial", "tangential")), 2.0)]
    beside = [("plot_clinical_maps", (outdir, "final", RESULT, ("pachymetry",)), 1.0)]
    pending = plotter.compute("analysis.clinical:state_or_error", (grid, displacement), own, beside=beside,
                              overlap=overlap)
    value = pending.result()
    plotter.close()
    return value


@pytest.mark.serial
@pytest.mark.parametrize("partner", [False, True])
def test_a_value_computed_in_the_worker_is_the_one_in_line_and_its_figures_match(tmp_path, partner):
    from unit.test_plots import BULGE, GRID

    inline = _clinical_maps(Plotter(worker=False), tmp_path / "inline", GRID, BULGE)
    worker = _clinical_maps(Plotter(partner=partner), tmp_path / "worker", GRID, BULGE)
    assert worker[0].as_dict() == inline[0].as_dict()  # Sim-K, Kmax, ... of the anterior surface
    assert np.array_equal(worker[1].thickness_mm, inline[1].thickness_mm)
    names = sorted(p.name for p in (tmp_path / "inline").iterdir())
    assert names == ["pachymetry_final.png", "power_axial_final.png", "power_tangential_final.png"]
    for name in names:
        assert (tmp_path / "worker" / name).read_bytes() == (tmp_path / "inline" / name).read_bytes(), name


@pytest.mark.serial
def test_without_overlap_the_partner_draws_once_the_worker_has_drawn_its_own(tmp_path):
    """(the reference maps, drawn during the solve: one drawing process busy at a time)"""
    from unit.test_plots import BULGE, GRID

    _clinical_maps(Plotter(partner=True), tmp_path / "maps", GRID, BULGE, overlap=False)
    written = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "maps").iterdir()}
    assert written["pachymetry_final.png"] > max(written["power_axial_final.png"],
                                                 written["power_tangential_final.png"])


@pytest.mark.serial
def test_a_value_the_worker_cannot_compute_is_computed_in_line_with_its_error():
    plotter = Plotter()
    pending = plotter.compute("analysis.optics:keratometric_power_D", ("not a number",))
    with pytest.raises(TypeError):  # numpy's own error, raised where the run asks for the value
        pending.result()
    plotter.close()
    value = Plotter().compute("analysis.optics:keratometric_power_D", (np.array([0.1]),)).result()
    assert np.allclose(value, [33.75])  # 337.5 D mm × 0.1 / mm


@pytest.mark.serial
def test_a_value_from_a_dead_worker_is_computed_in_line():
    plotter = Plotter()
    plotter._worker.process.kill()
    plotter._worker.process.wait()
    pending = plotter.compute("analysis.optics:keratometric_power_D", (np.array([0.2]),))
    assert np.allclose(pending.result(), [67.5])
    with pytest.raises(PlotFailure):
        plotter.close()


@pytest.mark.serial
def test_a_cornea_run_starts_its_worker_first_and_a_run_without_figures_stops_it(monkeypatch):
    from cornea_fenicsx import plot_process
    from cornea_fenicsx.results.plot_worker import start_plotter

    monkeypatch.delenv(WORKERS_ENV, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    for argv, env in ((["/venv/bin/cornea", "check", "s.toml"], {}), (["/venv/bin/python", "run"], {}),
                      (["/venv/bin/cornea", "run", "s.toml"], {"PMI_RANK": "1", "PMI_SIZE": "2"})):
        for name, value in env.items():
            monkeypatch.setenv(name, value)
        plot_process.prestart(argv)
        assert plot_process.take_prestarted() is None, argv  # not `cornea run` on rank 0
    monkeypatch.setenv("PMI_RANK", "0")
    plot_process.prestart(["/venv/bin/cornea", "run", "s.toml"])  # rank 0 of 2: no partner
    process = plot_process._PRESTARTED[0]
    assert process.poll() is None and plot_process._PRESTARTED[2] is False
    assert start_plotter(False, 2) is None  # the scene draws no figures: the worker is stopped
    assert process.poll() is not None and plot_process.take_prestarted() is None
    plot_process.prestart(["/venv/bin/cornea", "run", "s.toml"])
    process = plot_process._PRESTARTED[0]
    plotter = start_plotter(True, 2)
    assert plotter._worker.process is process  # taken over, not started again
    plotter.close()
    assert process.returncode == 0


@pytest.mark.serial
def test_truss_files_written_beside_the_run_are_the_ones_written_in_line(tmp_path):
    """(`FieldWriter` beside a plot worker: its partner writes the levels' truss files in order,
    then moves the folder)"""
    from unit.test_plots import BULGE, GRID

    from cornea_fenicsx.geometry.biconic import CorneaGeometry
    from cornea_fenicsx.microstructure.trusswork import build_trusswork
    from cornea_fenicsx.results import truss_series
    from cornea_fenicsx.results.mirror import mirror_vectors, whole_grid

    whole, trusswork = whole_grid(CorneaGeometry(), GRID), build_trusswork(GRID)
    rng = np.random.default_rng(2)
    levels = [(f"trusses_{k:03d}.vtu", mirror_vectors(GRID, (k + 1) * BULGE), *rng.random((2, len(trusswork.kind))))
              for k in range(3)]
    plotter = Plotter(partner=True)

    def inline(jobs):
        for function, args, _ in jobs:
            getattr(truss_series, function.split(":")[1])(*args)

    for where, run in (("inline", inline), ("beside", plotter.submit_beside)):
        folder = tmp_path / where / ".fields.tmp"
        folder.mkdir(parents=True)
        for k, (name, *state) in enumerate(levels):
            setup = (GRID, trusswork, whole) if k == 0 else None
            run([("results.truss_series:write_level", (folder, name, *state, setup), 0.1)])
        run([("results.truss_series:move_fields", (folder, tmp_path / where / "fields"), 0.0)])
    plotter.close()
    for name, *_ in levels:
        assert (tmp_path / "beside" / "fields" / name).read_bytes() == (tmp_path / "inline" / "fields" / name).read_bytes()
    assert sorted(p.name for p in (tmp_path / "beside").iterdir()) == ["fields"]
