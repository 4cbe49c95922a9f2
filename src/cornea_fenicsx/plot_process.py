"""The plot worker's process: how it is started, and starting it early for `cornea run`.

A run's figures are drawn by a worker interpreter (results/plot_worker.py is the run's side of
it, results/plot_server.py the worker's). Importing matplotlib takes it ~0.6 s, longer than the
run's own start. So a `cornea run` console-script process starts its worker first of all
(`prestart`, from the package's __init__, before the MPI bootstrap and the scene) and the run
takes it over (`take_prestarted`) or stops it if the scene draws no figures. This module is of
the package's base: it imports no layer, and nothing heavy.
"""

from __future__ import annotations

import os
import sys

WORKER_ENV = "CORNEA_PLOT_WORKER"  # set in a worker's environment: the package skips MPI
WORKERS_ENV = "CORNEA_PLOT_WORKERS"  # the drawing processes (0: in line), `drawing_processes`
# MPI is not initialised when `prestart` runs: the launcher's environment tells the rank
# (MPICH's hydra, Open MPI, PMIx)
_RANK_ENV, _SIZE_ENV = ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK"), ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE")
_PRESTARTED = None  # (process, results fd, partner) of `prestart`, until it is taken


def drawing_processes(mpi_ranks: int) -> int:
    """How many processes draw the figures a run waits for at its end: the cores that rank 0's
    peers leave (rank 0 itself only waits then), at most 4; 0 to draw in line, without a worker.
    CORNEA_PLOT_WORKERS=N overrides."""
    if WORKERS_ENV in os.environ:
        return max(int(os.environ[WORKERS_ENV]), 0)
    return min(4, max(1, (os.cpu_count() or 1) - (mpi_ranks - 1)))


def spawn_worker(partner: bool):
    """A new worker interpreter: (its Popen, stdin and stderr piped; the read end of the pipe
    of its computed values). In its own session: a terminal's Ctrl-C (SIGINT to the whole
    foreground group) reaches the run, which stops after its last converged level and still
    waits for the figures of it; it must not kill the worker drawing them."""
    import subprocess

    env = {**os.environ, WORKER_ENV: "1"}
    read, write = os.pipe()
    argv = [sys.executable, "-m", f"{__package__}.results.plot_server", "--results", str(write)]
    try:
        process = subprocess.Popen(argv + (["--partner"] if partner else []), stdin=subprocess.PIPE,
                                   stderr=subprocess.PIPE, env=env, start_new_session=True,
                                   pass_fds=(write,))
    except BaseException:
        os.close(read)
        raise
    finally:
        os.close(write)
    return process, read


def prestart(argv: list[str]) -> None:
    """For a `cornea run` console-script process (`argv` = sys.argv) on MPI rank 0: start its
    plot worker now, before the MPI bootstrap (~0.2 s) and the scene, so that its import of
    matplotlib overlaps the whole of the run's own start. A run that ends before it takes the
    worker (bad input) closes the worker's stdin as it exits, and the worker ends then."""
    global _PRESTARTED
    if _PRESTARTED is not None or len(argv) < 2 or os.path.basename(argv[0]) != "cornea" or argv[1] != "run":
        return
    if os.environ.get(WORKER_ENV) == "1" or _environment_int(_RANK_ENV, 0) != 0:
        return
    drawers = drawing_processes(_environment_int(_SIZE_ENV, 1))
    if drawers > 0:
        try:
            _PRESTARTED = (*spawn_worker(drawers >= 2), drawers >= 2)
        except OSError:  # no process to be had: the run draws in line
            pass


def take_prestarted():
    """(process, results fd, partner) of the worker `prestart` started, once; or None."""
    global _PRESTARTED
    started, _PRESTARTED = _PRESTARTED, None
    return started


def _environment_int(names, default: int) -> int:
    for name in names:
        if os.environ.get(name, "").isdigit():
            return int(os.environ[name])
    return default
