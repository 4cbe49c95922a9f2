"""What a run shows and hears at the terminal: a progress bar over the load levels, and Ctrl-C
(SIGINT) turned into a collective stop after the last converged level."""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass

from mpi4py import MPI


@dataclass
class Progress:
    """A tqdm bar over the load levels on rank 0 (nothing elsewhere or when quiet)."""

    total: int
    enabled: bool

    def __post_init__(self):
        self.bar = None
        if self.enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=self.total, unit="step", desc="IOP", leave=True)

    def update(self, record, unit: str):
        if self.bar is not None:
            self.bar.set_postfix_str(f"{record.iop_mmHg:g} mmHg, {record.iterations} {unit}")
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


INTERRUPT_AFTER_ENV = "CORNEA_TEST_INTERRUPT_AFTER_LEVEL"  # test hook: act as Ctrl-C after level N


class Interrupted(Exception):
    """Ctrl-C (SIGINT) arrived; the run stopped after the last converged level."""


class InterruptFlag:
    """SIGINT sets a flag that every rank checks (collectively) after each converged level, so
    all ranks stop at the same point; a second Ctrl-C interrupts at once."""

    def __init__(self, comm):
        self.comm, self.raised = comm, False
        self.after = int(os.environ.get(INTERRUPT_AFTER_ENV, "0") or 0)
        self._previous = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame):
        self.raised = True
        signal.signal(signal.SIGINT, self._previous)

    def check(self, levels_done: int) -> None:
        hook = self.after > 0 and levels_done >= self.after
        if self.comm.allreduce(self.raised or hook, op=MPI.LOR):
            raise Interrupted()

    def restore(self):
        signal.signal(signal.SIGINT, self._previous)
