"""The plot worker's side (results/plot_worker.py is the run's): a process that draws the figures
of `plots.py` it is sent, forks drawers for a batch drawn in parallel and a partner for the
figures drawn beside it, and computes the values `Plotter.compute` asks for.

Run as `python -m cornea_fenicsx.results.plot_server --results FD [--partner]` with
CORNEA_PLOT_WORKER=1 (no MPI: `cornea_fenicsx/__init__`). Its stdin carries batches, each
framed as its pickle's length then the pickle: (parallel, jobs, beside) of (function, args,
cost) jobs, `WARM_UP`, or ("compute", function, args, parallel, jobs, beside jobs, overlap). The values
go back through the pipe FD in the order asked, each (ok, value or error line). It exits 0
once every figure is written, else with the first error on its stderr.
"""

from __future__ import annotations

import os
import pickle
import select
import struct
import sys


class PlotFailure(RuntimeError):
    """A figure could not be drawn (the worker's error, first line)."""


class RESULT:
    """In the args of the jobs given to `Plotter.compute`: the value it computed."""


def compute(function: str, args):
    """function(*args), function "module:name" of the package."""
    import importlib

    module, name = function.split(":")
    return getattr(importlib.import_module(f"{__package__.rpartition('.')[0]}.{module}"), name)(*args)


def with_value(jobs: list, value) -> list:
    """The jobs with RESULT in their args replaced by value."""
    return [(function, tuple(value if a is RESULT else a for a in args), cost) for function, args, cost in jobs]


def draw(function: str, args) -> None:
    """plots.function(*args), or function "module:name" of the package: a result file written
    beside the figures (e.g. "results.truss_series:write_level")."""
    from . import plots

    if any(a is RESULT for a in args):  # (a figure would take the marker for its data)
        raise RuntimeError(f"{function}: RESULT stands for a value only in the jobs of Plotter.compute")
    if ":" in function:
        compute(function, args)
        return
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
    return _fork(lambda: [draw(function, args) for function, args, _ in jobs])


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


def optional(function: str) -> bool:
    """Whether a job may be dropped when other work waits: the background of a plot whose
    data are predicted (`plots.prepare_iop_apex`, sent during the last level), which the
    plot renders itself if it is missing or was mispredicted."""
    return function == "prepare_iop_apex"


def _draw_batch(parallel: int, jobs: list, waiting=lambda: False) -> None:
    """Draw the jobs, the first share here and the others in forked children; optional ones
    only while nothing is `waiting()`."""
    parts = share_out(jobs, parallel)
    children = [_fork_drawer(part) for part in parts[1:]]
    try:
        for function, args, _ in parts[0]:
            if not (optional(function) and waiting()):
                draw(function, args)
    finally:
        _wait_for(children)


WARM_UP = (0, [], False)  # parallel 0: the batch that asks to warm the layouts (Plotter.warm_up)
_FRAME = "<Q"  # each batch is its pickle's length, then the pickle


def framed(obj) -> bytes:
    """obj as one frame: its pickle's length, then the pickle (`receive` reads it)."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return struct.pack(_FRAME, len(data)) + data


def receive(fd: int):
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
        self.pipe.write(framed(batch))
        self.pipe.flush()

    def close(self) -> None:
        """End its pipe and wait for it; raise if it failed."""
        self.pipe.close()
        _wait_for([self.pid])


def _partner_loop(fd: int, worker_end: int) -> None:
    from . import plots

    os.close(worker_end)  # (the fork's copy: else the pipe would never end)
    while (batch := receive(fd)) is not None:
        parallel, jobs, _ = batch
        if parallel == 0:  # WARM_UP (what run.py draws beside the worker: the line plots)
            plots.warm_up(stop=lambda: _pending(fd), layouts=plots.LINE_LAYOUTS)
        if jobs:
            _draw_batch(1, jobs, waiting=lambda: _pending(fd))  # (in this process: one share)


class _Results:
    """The worker's end of the pipe of computed values (`Plotter.compute`)."""

    def __init__(self, fd: int | None):
        self.pipe = os.fdopen(fd, "wb") if fd is not None else None

    def send(self, ok: bool, value) -> None:
        if self.pipe is not None:
            self.pipe.write(framed((ok, value)))
            self.pipe.flush()

    def close(self) -> None:
        if self.pipe is not None:
            self.pipe.close()


def _compute_batch(batch, results: _Results):
    """A compute batch's value handed back (or its error's first line), and its (jobs,
    parallel, beside jobs) with the value in their args; no jobs if it failed."""
    _, function, args, parallel, jobs, beside, _ = batch
    try:
        value = compute(function, args)
    except Exception as err:  # the parent computes it again in line, and reports the error there
        results.send(False, f"{type(err).__name__}: {err}")
        return [], parallel, []
    results.send(True, value)
    return with_value(jobs, value), parallel, with_value(beside, value)


def serve(fd: int, partner: bool = False, results_fd: int | None = None) -> None:
    """The worker's loop: draw each (parallel, jobs, beside) batch from the pipe `fd` until it
    ends; a batch `beside` goes to the partner (`_Partner`) or, without one, to a child forked
    for it. A compute batch's value goes back through `results_fd` first, then its jobs are
    drawn with it, those beside it sent to the partner before (overlap) or after them (so that
    one drawing process is busy at a time, beside a solve that needs the other core). A warm-up
    stops when a batch waits: drawing it warms its layouts anyway; with a partner, the partner
    warms (the worker's own layouts are the reference maps')."""
    from . import plots
    # matplotlib itself (plots imports it at its first figure): ~0.5 s, done while the parent
    # builds the model instead of when the first map arrives
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib import figure  # noqa: F401

    partner = _Partner() if partner else None
    results = _Results(results_fd)
    beside = []  # the drawers of `submit_beside` without a partner, waited for at the end
    try:
        while (batch := receive(fd)) is not None:
            if batch[0] == "compute":
                jobs, parallel, detached_jobs = _compute_batch(batch, results)
                overlap = batch[-1]
                if detached_jobs and partner is not None and overlap:  # (first: it starts on them while this draws)
                    partner.send((1, detached_jobs, True))
                elif detached_jobs and partner is None:
                    beside.append(_fork_drawer(detached_jobs))
                if jobs:
                    _draw_batch(parallel, jobs)
                if detached_jobs and partner is not None and not overlap:  # (after: one of us draws at a time)
                    partner.send((1, detached_jobs, True))
                continue
            parallel, jobs, detached = batch
            warm = parallel == 0  # WARM_UP
            if partner is not None and (detached or warm):
                partner.send(batch)
            elif detached:
                beside.append(_fork_drawer(jobs))
            elif warm:
                plots.warm_up(stop=lambda: _pending(fd))
            elif jobs:
                _draw_batch(parallel, jobs, waiting=lambda: _pending(fd))
    finally:
        results.close()
        try:
            _wait_for(beside)
        finally:
            if partner is not None:
                partner.close()


if __name__ == "__main__":
    # served by the package's module, not this __main__ copy of it: what the parent pickles
    # (RESULT) then unpickles to the same objects
    import importlib

    argv = sys.argv[1:]
    importlib.import_module(__spec__.name).serve(sys.stdin.fileno(), partner="--partner" in argv,
                      results_fd=int(argv[argv.index("--results") + 1]) if "--results" in argv else None)
    # every figure is written (atomically) and nothing else is pending: skip the interpreter's
    # tear-down of matplotlib's modules, ~0.1 s the run would wait for
    sys.stderr.flush()
    os._exit(0)
