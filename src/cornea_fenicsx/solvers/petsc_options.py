"""PETSc options owned by one solver object. Each gets its own prefix, and its options are in
the global database only while the object works (`scoped`: around `setFromOptions` and around
each solve, where PETSc reads them, e.g. MUMPS at its first factorisation, GAMG's level
smoothers at every set-up), and removed right after. So one scene's `petsc_options` never leak
into a later solver in the same process (calibration, unload, tests, benchmarks build many)."""

from __future__ import annotations

import contextlib
import itertools

from petsc4py import PETSc

# Instances are created collectively (every rank in the same order), so every rank counts alike.
_instances = itertools.count()


def unique_prefix(kind: str) -> str:
    """A fresh options prefix, e.g. 'cornea_newton_3_'."""
    return f"cornea_{kind}_{next(_instances)}_"


@contextlib.contextmanager
def scoped(prefix: str, options: dict):
    """`options` (keys without the prefix) under `prefix` in the global database, for the
    duration of the block only (removed even if it raised)."""
    db = PETSc.Options()
    keys = [prefix + str(key) for key in options]
    try:
        for key, value in zip(keys, options.values()):
            db[key] = value
        yield
    finally:
        for key in keys:
            db.delValue(key)


def present(prefix: str) -> list[str]:
    """The options in the global database under `prefix` (none outside a `scoped` block)."""
    return sorted(k for k in PETSc.Options().getAll() if k.startswith(prefix))
