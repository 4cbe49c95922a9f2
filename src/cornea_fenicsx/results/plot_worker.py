"""Figures drawn in worker processes beside the solve.

A run's figures cost more than its solve if drawn in line: importing matplotlib alone takes
about half as long as the demo's ten Newton levels (docs/performance.md). The solve uses one
core per MPI rank, so on rank 0 a `Plotter` starts a worker interpreter as soon as the scene is
valid (`start_plotter`, before this process imports dolfinx); it imports matplotlib while the
model is built, draws the reference maps during the solve, then warms the layouts they did not
(`warm_up`), and draws the figures of the last level while the run writes its tables: the
line plots at once, beside it (`submit_beside`: in its partner, a drawing process it forks at
its start, or else in a child forked for them), the maps once their clinical state is computed.
`close()` waits for them, so every figure exists when the run returns.

A worker is `python -m cornea_fenicsx.results.plot_worker` with CORNEA_PLOT_WORKER=1 in its
environment, which makes the package skip the MPI/PETSc bootstrap (`cornea_fenicsx/__init__`):
it never loads mpi4py, so it is no MPI process, also under mpirun. Jobs are pickled calls of
the functions in `plots.py`, sent through the worker's stdin by a writer thread (the parent
never blocks on a busy worker). CORNEA_PLOT_WORKERS=0 draws in line (same functions, same
files), e.g. to profile.
"""

from __future__ import annotations

import os
import pickle
import queue
import select
import signal
import struct
import subprocess
import sys
import threading

WORKER_ENV = "CORNEA_PLOT_WORKER"
WORKERS_ENV = "CORNEA_PLOT_WORKERS"


class PlotFailure(RuntimeError):
    """A figure could not be drawn (the worker's error, first line)."""


def drawing_processes(mpi_ranks: int) -> int:
    """How many processes draw the figures a run waits for at its end: the cores that rank 0's
    peers leave (rank 0 itself only waits then), at most 4; 0 to draw in line, without a worker.
    CORNEA_PLOT_WORKERS=N overrides."""
    if WORKERS_ENV in os.environ:
        return max(int(os.environ[WORKERS_ENV]), 0)
    return min(4, max(1, (os.cpu_count() or 1) - (mpi_ranks - 1)))


def start_plotter(enabled: bool, mpi_ranks: int) -> "Plotter | None":
    """A run's Plotter, its worker started now (None where `enabled` is False: no figures, or
    not rank 0)."""
    drawers = drawing_processes(mpi_ranks)
    return Plotter(drawers > 0, partner=drawers >= 2) if enabled else None


class _Worker:
    """One worker interpreter and the thread that feeds its stdin."""

    def __init__(self, partner: bool = False):
        # PETSc's initialisation (the first dolfinx import) sets SIGPIPE back to its default, so a
        # write to a worker that has died would kill this process; Python's own default ignores
        # it, and the writer thread then sees the BrokenPipeError it handles
        try:
            signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        except ValueError:  # not the main thread: the disposition stays as it is
            pass
        env = {**os.environ, WORKER_ENV: "1"}
        # its own session: a terminal's Ctrl-C (SIGINT to the whole foreground group) reaches the
        # run, which stops after its last converged level and still waits for the figures of it;
        # it must not kill the worker drawing them
        argv = [sys.executable, "-m", __name__] + (["--partner"] if partner else [])
        self.process = subprocess.Popen(argv, stdin=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                                        start_new_session=True)
        self.jobs: queue.Queue = queue.Queue()
        self.thread = threading.Thread(target=self._feed, daemon=True)
        self.thread.start()

    def _feed(self):
        stdin = self.process.stdin
        try:
            while (job := self.jobs.get()) is not None:
                data = pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)
                stdin.write(struct.pack(_FRAME, len(data)) + data)  # framed: see _receive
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
    the figures drawn beside it (`submit_beside`)."""

    def __init__(self, worker: bool = True, partner: bool = False):
        self._worker = None
        if worker:
            try:
                self._worker = _Worker(partner)
            except OSError:  # no process to be had (limits, a sandbox): the same figures, in line
                self._worker = None

    def warm_up(self) -> None:
        """Draw the kept layouts that no figure drew yet once, to no file, after the figures
        submitted so far: the figures the run waits for at its end are then redraws."""
        if self._worker is not None:
            self._worker.jobs.put(_WARM_UP)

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
        batch at once: in its partner (`_Partner`) or else in a process forked for them. For
        figures whose data is known before the next batch's is computed."""
        self._put(jobs, 1, beside=True)

    def _put(self, jobs: list, parallel: int, beside: bool) -> None:
        if self._worker is None:
            for function, args, _ in jobs:
                _draw(function, args)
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


def _draw(function: str, args) -> None:
    from . import plots

    getattr(plots, function)(*args)


def share_out(jobs: list, parallel: int) -> list[list]:
    """The jobs in at most `parallel` lists whose largest total cost is the least possible (all
    ways tried for a run's few figures; beyond that, longest first, each to the least loaded
    list), each list in the jobs' own order, none empty."""
    import itertools

    parallel = max(1, min(parallel, len(jobs)))
    costs = [job[2] for job in jobs]
    if parallel ** len(jobs) <= 256:
        def load(owners):
            return max(sum(c for c, o in zip(costs, owners) if o == k) for k in range(parallel))
        owners = min(itertools.product(range(parallel), repeat=len(jobs)), key=load)
    else:
        loads, owners = [0.0] * parallel, [0] * len(jobs)
        for k in sorted(range(len(jobs)), key=lambda k: -costs[k]):
            owners[k] = loads.index(min(loads))
            loads[owners[k]] += costs[k]
    lists = [[job for job, o in zip(jobs, owners) if o == k] for k in range(parallel)]
    return [part for part in lists if part]


def _fork_drawer(jobs: list) -> int:
    """A forked child that draws `jobs` and ends: its pid."""
    return _fork(lambda: [_draw(function, args) for function, args, _ in jobs])


def _fork(target) -> int:
    """A forked child that runs target() and ends without the parent's clean-up (status 1 if
    it raised, its traceback printed): its pid."""
    pid = os.fork()
    if pid == 0:
        status = 0
        try:
            target()
        except BaseException:
            import traceback
            traceback.print_exc()
            status = 1
        finally:
            sys.stderr.flush()
            os._exit(status)
    return pid


def _wait_for(children: list[int]) -> None:
    """Wait for the forked drawers; raise if one failed (it has printed its error)."""
    failed = [pid for pid in children if os.waitpid(pid, 0)[1] != 0]
    if failed:
        raise PlotFailure(f"{len(failed)} forked drawing process(es) failed")


def _draw_batch(parallel: int, jobs: list) -> None:
    """Draw the jobs, the first share here and the others in forked children."""
    parts = share_out(jobs, parallel)
    children = [_fork_drawer(part) for part in parts[1:]]
    try:
        for function, args, _ in parts[0]:
            _draw(function, args)
    finally:
        _wait_for(children)


_WARM_UP = (0, [], False)  # parallel 0: the batch that asks to warm the layouts (Plotter.warm_up)
_FRAME = "<Q"  # each batch is its pickle's length, then the pickle


def _receive(fd: int):
    """The next batch from the pipe `fd`, or None at its end. Read unbuffered, so that
    `_pending` sees whether another batch is waiting."""
    def read(n):
        chunks, got = [], 0  # (a pipe gives ≤ 64 KiB a read: joined once, not concatenated)
        while got < n and (chunk := os.read(fd, n - got)):
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    head = read(struct.calcsize(_FRAME))
    if not head:
        return None
    return pickle.loads(read(struct.unpack(_FRAME, head)[0]))


def _pending(fd: int) -> bool:
    return bool(select.select([fd], [], [], 0)[0])


class _Partner:
    """A drawing process the worker forks before it draws anything, fed through a pipe of its
    own: it draws the batches drawn beside the worker. A child forked at the last level instead
    would pay, in its first figures and in the worker's, for the pages the fork left shared
    (copy on write: ~50 ms each); this one pays during the solve, as it warms its layouts."""

    def __init__(self):
        read, write = os.pipe()
        self.pid = _fork(lambda: _partner_loop(read, write))
        os.close(read)
        try:  # a batch (a grid, its displacements) can exceed a pipe's 64 KiB: no wait to send it
            import fcntl
            fcntl.fcntl(write, fcntl.F_SETPIPE_SZ, 1 << 20)
        except (ImportError, AttributeError, OSError):
            pass
        self.pipe = os.fdopen(write, "wb")

    def send(self, batch) -> None:
        data = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
        self.pipe.write(struct.pack(_FRAME, len(data)) + data)
        self.pipe.flush()

    def close(self) -> None:
        """End its pipe and wait for it; raise if it failed."""
        self.pipe.close()
        _wait_for([self.pid])


def _partner_loop(fd: int, worker_end: int) -> None:
    from . import plots

    os.close(worker_end)  # (the fork's copy: else the pipe would never end)
    while (batch := _receive(fd)) is not None:
        parallel, jobs, _ = batch
        if parallel == 0:  # _WARM_UP (what run.py draws beside the worker: the line plots)
            plots.warm_up(stop=lambda: _pending(fd), layouts=plots.LINE_LAYOUTS)
        for function, args, _ in jobs:
            _draw(function, args)


def _serve(fd: int, partner: bool = False) -> None:
    """The worker's loop: draw each (parallel, jobs, beside) batch from the pipe `fd` until it
    ends; a batch `beside` goes to the partner (`_Partner`) or, without one, to a child forked
    for it. A warm-up stops when a batch waits: drawing it warms its layouts anyway; with a
    partner, the partner warms (the worker's own layouts are the reference maps')."""
    from . import plots
    # matplotlib itself (plots imports it at its first figure): ~0.5 s, done while the parent
    # builds the model instead of when the first map arrives
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib import figure  # noqa: F401

    partner = _Partner() if partner else None
    beside = []  # the drawers of `submit_beside` without a partner, waited for at the end
    try:
        while (batch := _receive(fd)) is not None:
            parallel, jobs, detached = batch
            warm = parallel == 0  # _WARM_UP
            if partner is not None and (detached or warm):
                partner.send(batch)
            elif detached:
                beside.append(_fork_drawer(jobs))
            elif warm:
                plots.warm_up(stop=lambda: _pending(fd))
            elif jobs:
                _draw_batch(parallel, jobs)
    finally:
        try:
            _wait_for(beside)
        finally:
            if partner is not None:
                partner.close()


if __name__ == "__main__":
    _serve(sys.stdin.fileno(), partner="--partner" in sys.argv[1:])
    # every figure is written (atomically) and nothing else is pending: skip the interpreter's
    # tear-down of matplotlib's modules, ~0.1 s the run would wait for
    sys.stderr.flush()
    os._exit(0)
