"""cornea-fenicsx: the coupled multiscale model of the human cornea on FEniCSx.

Layers, one subpackage each, each importing only those to its left (docs/architecture.md):
geometry -> constitutive -> microstructure -> fem -> solvers -> analysis -> results
-> workflows -> cli.
"""

import os

# One BLAS/OpenMP thread per process unless the user says otherwise: parallelism here is MPI
# ranks, and the BLAS calls are small (fits, dense factor blocks), so a second thread only
# spins beside a busy core (docs/performance.md). Must run before numpy loads OpenBLAS.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# The one place the wheel's bootstrap runs: it must precede every dolfinx/petsc4py import,
# and every submodule import passes through this package's __init__ first. It loads mpi4py
# (MPI_Init), so a plot worker (results/plot_worker.py), which draws figures with numpy and
# matplotlib only, skips it: it is then no MPI process, also when its parent runs under mpirun.
if os.environ.get("CORNEA_PLOT_WORKER") != "1":
    import sys

    from .plot_process import prestart

    prestart(sys.argv)  # `cornea run`: its plot worker, started before this bootstrap (~0.2 s)
    import dolfinx_solver  # noqa: F401

__version__ = "0.1.0"
