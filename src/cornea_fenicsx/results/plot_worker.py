"""Figures drawn in worker processes beside the solve.

A run's figures cost more than its solve if drawn in line: importing matplotlib alone takes
about half as long as the demo's ten Newton levels (docs/performance.md). The solve uses one
core per MPI rank, so on rank 0 a `Plotter` starts a worker interpreter as soon as the scene is
valid (`start_plotter`, before this process imports dolfinx); it imports matplotlib while the
model is built, draws the reference maps during the solve, then warms the layouts they did not
(`warm_up`), and draws the figures of the last level while the run writes its tables: the
line plots at once, beside it (`submit_beside`: in its partner, a drawing process it forks at
its start, or else in a child forked for them), the maps once their clinical state is computed.
`close()` waits for them, so every figure exists when the run returns. A figure's data can be
computed in the worker too (`Plotter.compute`: the clinical states, which rank 0 would
otherwise compute in line before the solve and after it): the worker hands the value back
through a pipe of its own, then draws the figures of it.

A worker is `python -m cornea_fenicsx.results.plot_server` (results/plot_server.py: the worker's
side) with CORNEA_PLOT_WORKER=1 in its environment, which makes the package skip the MPI/PETSc bootstrap (`cornea_fenicsx/__init__`):
it never loads mpi4py, so it is no MPI process, also under mpirun. Jobs are pickled calls of
the functions in `plots.py`, sent through the worker's stdin by a writer thread (the parent
never blocks on a busy worker). CORNEA_PLOT_WORKERS=0 draws in line (same functions, same
files), e.g. to profile.
"""

from __future__ import annotations

import os
import pickle
import queue
import signal
import threading

from ..plot_process import WORKER_ENV, WORKERS_ENV, drawing_processes, spawn_worker, take_prestarted
from .plot_server import RESULT, WARM_UP, PlotFailure, compute, draw, framed, receive, share_out, with_value

__all__ = ["RESULT", "WORKER_ENV", "WORKERS_ENV", "PlotFailure", "Pending", "Plotter", "drawing_processes",
           "share_out", "start_plotter"]


def start_plotter(enabled: bool, mpi_ranks: int) -> "Plotter | None":
    """A run's Plotter, its worker the one `plot_process.prestart` started, or started now (None
    where `enabled` is False: no figures, or not rank 0; a worker started early is stopped)."""
    drawers = drawing_processes(mpi_ranks)
    started = take_prestarted()
    worker = _Worker(started[2], started[:2]) if started is not None else None
    if worker is not None and (not enabled or worker.partner != (drawers >= 2)):
        worker.kill()
        worker = None
    return Plotter(drawers > 0, partner=drawers >= 2, started=worker) if enabled else None


class _Worker:
    """One worker interpreter and the thread that feeds its stdin."""

    def __init__(self, partner: bool = False, spawned=None):
        """spawned: (process, results fd) of `plot_process.spawn_worker`, else a new worker."""
        self.partner = partner
        # PETSc's initialisation (the first dolfinx import) sets SIGPIPE back to its default, so a
        # write to a worker that has died would kill this process; Python's own default ignores
        # it, and the writer thread then sees the BrokenPipeError it handles
        try:
            signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        except ValueError:  # not the main thread: the disposition stays as it is
            pass
        self.process, read = spawned if spawned is not None else spawn_worker(partner)
        self.jobs: queue.Queue = queue.Queue()
        self.thread = threading.Thread(target=self._feed, daemon=True)
        self.thread.start()
        self.results: queue.Queue = queue.Queue()
        self.received: list = []
        self.asked = 0
        threading.Thread(target=self._collect, args=(read,), daemon=True).start()

    def _collect(self, fd: int):
        """Read the worker's values as they come (so that it never waits to hand one back)."""
        try:
            while (item := receive(fd)) is not None:
                self.results.put(item)
        except (OSError, EOFError, pickle.UnpicklingError):
            pass
        finally:
            os.close(fd)
            self.results.put(None)  # the worker is gone

    def value(self, k: int):
        """The k-th value asked for (waits for it); PlotFailure if the worker could not give it."""
        while len(self.received) <= k:
            item = self.results.get()
            if item is None:
                self.results.put(None)  # (for the next caller)
                raise PlotFailure("the plot worker ended before it handed a value back")
            self.received.append(item)
        ok, value = self.received[k]
        if not ok:
            raise PlotFailure(value)
        return value

    def _feed(self):
        stdin = self.process.stdin
        try:
            while (job := self.jobs.get()) is not None:
                stdin.write(framed(job))
                stdin.flush()
        except (BrokenPipeError, OSError):
            pass  # the worker died: close() reports its error
        finally:
            try:
                stdin.close()
            except OSError:
                pass

    def finish(self) -> str | None:
        """Wait for the worker; None, or its first error (the line naming the exception; a
        forked drawer's comes before the worker's own)."""
        self.jobs.put(None)
        self.thread.join()
        err = self.process.stderr.read().decode(errors="replace")
        self.process.stderr.close()
        if self.process.wait() == 0:
            return None
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln[0].isspace()
                 and not ln.startswith("Traceback")]
        return lines[0] if lines else f"plot worker exited with status {self.process.returncode}"

    def kill(self) -> None:
        """Stop the worker and any drawers it forked (its process group)."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.jobs.put(None)
        self.thread.join()
        self.process.wait()
        self.process.stderr.close()


class Plotter:
    """Draw figures (functions of `plots.py`, by name) in a worker process, or in line when
    `worker` is False. partner: the worker forks a second drawing process at its start, for
    the figures drawn beside it (`submit_beside`). started: a worker started in advance
    (`prestart`), to use instead of a new one."""

    def __init__(self, worker: bool = True, partner: bool = False, started: "_Worker | None" = None):
        self._worker = started
        if worker and started is None:
            try:
                self._worker = _Worker(partner)
            except OSError:  # no process to be had (limits, a sandbox): the same figures, in line
                self._worker = None

    @property
    def in_background(self) -> bool:
        """Whether figures are drawn in a worker process (else in line, in this one)."""
        return self._worker is not None

    def warm_up(self) -> None:
        """Draw the kept layouts that no figure drew yet once, to no file, after the figures
        submitted so far: the figures the run waits for at its end are then redraws."""
        if self._worker is not None:
            self._worker.jobs.put(WARM_UP)

    def submit(self, function: str, *args) -> None:
        """Draw `function(*args)`, in the background: for figures the run does not wait for."""
        self.submit_batch([(function, args, 1.0)], parallel=1)

    def submit_batch(self, jobs: list, parallel: int = 1) -> None:
        """Draw the (function, args, cost) jobs in `parallel` processes, forked by the worker
        (which has matplotlib loaded: a fork starts drawing at once; it is no MPI process, so
        forking is safe). The jobs are shared out by their costs, longest first."""
        self._put(jobs, parallel, beside=False)

    def submit_beside(self, jobs: list) -> None:
        """Draw the (function, args, cost) jobs beside the worker, which goes on with the next
        batch at once: in its partner (`plot_server._Partner`) or else in a process forked for them. For
        figures whose data is known before the next batch's is computed."""
        self._put(jobs, 1, beside=True)

    def compute(self, function: str, args: tuple, jobs: list = (), parallel: int = 1,
                beside: list = (), overlap: bool = True) -> "Pending":
        """`function(*args)`, "module:name" of the package (e.g. "analysis.clinical:state_or_error"),
        computed in the worker, which hands the value back, then draws the (function, args, cost)
        `jobs` in `parallel` processes and the `beside` ones as `submit_beside` does; RESULT in
        their args stands for the value. overlap: the partner starts on the `beside` jobs at
        once (figures the run waits for); else once the worker has drawn its own, so that one
        drawing process is busy at a time (figures drawn during the solve, which needs the
        other core). In line without a worker. The value is the returned Pending's `result()`;
        where the worker could not give it, it is computed in line then."""
        if self._worker is None:
            value = compute(function, args)
            self._put(with_value(list(jobs) + list(beside), value), parallel, beside=False)
            return Pending(lambda: value)
        worker, k = self._worker, self._worker.asked
        worker.asked += 1
        worker.jobs.put(("compute", function, args, max(1, parallel), list(jobs), list(beside), overlap))

        def fetch():
            try:
                return worker.value(k)
            except PlotFailure:  # the figures' failure is close()'s to report; the value is the run's
                return compute(function, args)
        return Pending(fetch)

    def _put(self, jobs: list, parallel: int, beside: bool) -> None:
        if self._worker is None:
            for function, args, _ in jobs:
                draw(function, args)
            return
        self._worker.jobs.put((max(1, parallel), list(jobs), beside))

    def close(self) -> None:
        """Wait until every figure is written; PlotFailure if one could not be."""
        worker, self._worker = self._worker, None
        if worker is not None and (error := worker.finish()):
            raise PlotFailure(f"a figure could not be drawn: {error}")

    def abort(self) -> None:
        """Stop the worker without waiting for its figures (the run failed otherwise)."""
        worker, self._worker = self._worker, None
        if worker is not None:
            worker.kill()


class Pending:
    """A value being computed (`Plotter.compute`): `result()` waits for it, once."""

    def __init__(self, fetch):
        self._fetch, self._done, self._value = fetch, False, None

    def result(self):
        if not self._done:
            self._value, self._done = self._fetch(), True
        return self._value


