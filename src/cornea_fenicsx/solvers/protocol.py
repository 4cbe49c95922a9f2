"""What a solver may know of a model: the protocol below, and nothing else (no import of the
package's `fem` layer). `fem.CorneaModel` implements it; a test double can too."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Model(Protocol):
    """A discretised quasi-static problem R(u; p) = 0 on PETSc vectors.

    comm                 its MPI communicator (mpi4py)
    state                the current displacement as a PETSc Vec (read only; see set_state)
    load_parameter       the current load p (the IOP in MPa): the load path's coordinate
    set_load_parameter(p)  make p the current load (residual, jacobian, load_vector use it)
    tangent_is_symmetric  whether jacobian() gives a symmetric J at every state and load (to
                         round-off): the direct solver then factors it as LDLᵀ, else LU
    set_state(x)         make x the current displacement
    residual(x, b)       b = R(x) = internal − external forces, Dirichlet rows x − g
    jacobian(x, J)       J = dR/du at x, unit rows and columns for Dirichlet dofs
    load_vector(x, f)    f = −∂R/∂p at x: the external force per unit load parameter (a
                         follower load's depends on x), zero in Dirichlet rows. The
                         arc-length solver needs it (its bordering solves K δu_F = f)
    create_vector()      a new Vec on the state's layout; the caller destroys it
    create_matrix()      a new Mat with the Jacobian's sparsity; the caller destroys it
    external_force_norm()  ||F_ext||_2 at the current state (the convergence scale of DR)
    rigid_body_modes()   (PETSc NullSpace, storage to keep alive): the near-nullspace of GAMG
    column_blocks()      a global block id per owned dof (the block mass of DR)
    stretch_limited_fraction(x, dx, limit)  α ≤ 1 such that x + α dx changes no truss's
                         stretch by more than limit (to first order; 1 without trusses;
                         collective): DR's strain_limit
    damaged_dofs()       global indices of the owned dofs of a soft (damaged) region, maybe
                         none (DR's V-cycle solves them exactly)
    """

    comm: object
    state: object
    load_parameter: float
    tangent_is_symmetric: bool

    def set_load_parameter(self, p: float) -> None: ...
    def set_state(self, x) -> None: ...
    def residual(self, x, b) -> None: ...
    def jacobian(self, x, J) -> None: ...
    def load_vector(self, x, f) -> None: ...
    def create_vector(self): ...
    def create_matrix(self): ...
    def external_force_norm(self) -> float: ...
    def rigid_body_modes(self): ...
    def column_blocks(self) -> np.ndarray: ...
    def damaged_dofs(self) -> np.ndarray: ...
    def stretch_limited_fraction(self, x, dx, limit: float) -> float: ...
