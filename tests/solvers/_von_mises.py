"""A test double of `solvers.protocol.Model`: the shallow von Mises truss with a soft spring in
series, built from the project's truss element (`microstructure.truss`), on PETSc vectors over
the communicator (every rank computes the 12 global values, each sets its owned rows).

Nodes: 0 (−a, 0, 0) and 1 (a, 0, 0), fixed; 2 the apex (0, h, 0); 3 the top (0, h + c, 0).
Trusses 0–2 and 1–2 (area A, law P = E(λ − 1), 𝒜 = E) and the spring 2–3 (area 1, law
P = k c (λ − 1): a linear spring of stiffness k). Only the apex and the top move, vertically
(the other ten dofs are Dirichlet rows, unit in the tangent); a dead load p pulls the top down.
With w, v the downward displacements of apex and top:

    p(w) = −2 A E (l/L − 1)(h − w)/l,   l = sqrt(a² + (h − w)²),  L = sqrt(a² + h²),
    v = w + p/k,
    dp/dw = 2 A E (1/L − a²/l³):  zero where l³ = a² L (the two limit points),

and the path is stable (the tangent positive definite) exactly where dp/dw > 0. With k below
max |dp/dw| the top's load–displacement curve snaps back (dv/dw < 0 around w = h).
"""

from __future__ import annotations

import numpy as np

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)
from petsc4py import PETSc

from cornea_fenicsx.microstructure.truss import truss_forces_and_tangents

APEX_Y, TOP_Y = 7, 10
N_DOFS = 12


class VonMisesTruss:
    """The model (see the module docstring); a, h, c in mm, A in mm², E in MPa, k in N/mm."""

    tangent_is_symmetric = True  # a dead load: the tangent is the energy's Hessian

    def __init__(self, comm, a=10.0, h=1.0, c=10.0, A=1.0, E=1000.0, k=0.5):
        self.comm, self.a, self.h, self.A, self.E, self.k = comm, a, h, A, E, k
        self.X = np.array([[-a, 0, 0], [a, 0, 0], [0, h, 0], [0, h + c, 0]], dtype=float)
        self.ends = np.array([[0, 2], [1, 2], [2, 3]])
        self.L = np.linalg.norm(self.X[self.ends[:, 1]] - self.X[self.ends[:, 0]], axis=1)
        self.areas = np.array([A, A, 1.0])
        self.moduli = np.array([E, E, k * c])
        self.free = np.array([APEX_Y, TOP_Y])
        self.fixed = np.setdiff1d(np.arange(N_DOFS), self.free)
        self.u = PETSc.Vec().createMPI(N_DOFS, comm=comm)
        self.u.set(0.0)
        self.lo, self.hi = self.u.getOwnershipRange()
        self.load_parameter = 0.0
        self.n_residuals = 0
        self.load_row = TOP_Y  # the dof the dead load pulls on (downwards)

    @property
    def state(self):
        return self.u

    # -- the protocol --------------------------------------------------------------------------
    def set_load_parameter(self, p):
        self.load_parameter = float(p)

    def set_state(self, x):
        x.copy(self.u)

    def create_vector(self):
        v = self.u.duplicate()
        v.set(0.0)
        return v

    def create_matrix(self):
        n_local = self.hi - self.lo
        J = PETSc.Mat().createAIJ(((n_local, N_DOFS), (n_local, N_DOFS)),
                                  nnz=(n_local, N_DOFS - n_local), comm=self.comm)
        J.setUp()
        return J

    def residual(self, x, b):
        self.set_state(x)
        self.n_residuals += 1
        xg = gather(x)
        R, _ = self._assemble(xg, want_tangent=False)
        R[self.load_row] += self.load_parameter  # R = internal − external, external −p ŷ there
        R[self.fixed] = xg[self.fixed]
        b.setArray(R[self.lo:self.hi])

    def jacobian(self, x, J):
        self.set_state(x)
        _, K = self._assemble(gather(x), want_tangent=True)
        K[self.fixed, :] = 0.0
        K[:, self.fixed] = 0.0
        K[self.fixed, self.fixed] = 1.0
        J.zeroEntries()
        J.setValues(np.arange(self.lo, self.hi, dtype=np.int32), np.arange(N_DOFS, dtype=np.int32),
                    K[self.lo:self.hi].ravel())
        J.assemble()

    def load_vector(self, x, f):
        """−∂R/∂p: −1 in the top's vertical row (a dead load: independent of x)."""
        g = np.zeros(N_DOFS)
        g[self.load_row] = -1.0
        f.setArray(g[self.lo:self.hi])

    def external_force_norm(self):
        return abs(self.load_parameter)

    def rigid_body_modes(self):
        raise NotImplementedError("no near-nullspace: the truss is fully supported")

    def column_blocks(self):
        return np.arange(self.lo, self.hi) // 3

    def damaged_dofs(self):
        return np.zeros(0, dtype=np.int64)  # no soft region

    # -- the truss element -------------------------------------------------------------------
    def _assemble(self, xg, want_tangent):
        """Global internal force (12,) and tangent (12, 12) from the truss element, scattered
        by np.add.at (no loop)."""
        pos = self.X + xg.reshape(-1, 3)
        moduli = self.moduli
        resp = truss_forces_and_tangents(pos[self.ends[:, 0]], pos[self.ends[:, 1]], self.L, self.areas,
                                         lambda lam: moduli * (lam - 1.0), lambda lam: moduli,
                                         want_tangent=want_tangent)
        idx = (3 * self.ends[:, :, None] + np.arange(3)).reshape(-1, 6)
        R = np.zeros(N_DOFS)
        np.add.at(R, idx, np.hstack([-resp.T_b, resp.T_b]))
        K = None
        if want_tangent:
            K = np.zeros((N_DOFS, N_DOFS))
            np.add.at(K, (idx[:, :, None], idx[:, None, :]), resp.K)
        return R, K

    # -- the exact path (test references) ------------------------------------------------------
    def exact_load(self, w):
        w = np.asarray(w, dtype=float)
        a, h = self.a, self.h
        l, L = np.sqrt(a * a + (h - w) ** 2), np.hypot(a, h)
        return -2.0 * self.A * self.E * (l / L - 1.0) * (h - w) / l

    def exact_slope(self, w):
        """dp/dw."""
        a, h = self.a, self.h
        l, L = np.sqrt(a * a + (h - np.asarray(w, dtype=float)) ** 2), np.hypot(a, h)
        return 2.0 * self.A * self.E * (1.0 / L - a * a / l**3)

    def exact_limits(self):
        """w at the two limit points (closed form: l³ = a² L)."""
        a, L = self.a, np.hypot(self.a, self.h)
        d = np.sqrt((a * a * L) ** (2.0 / 3.0) - a * a)
        return np.array([self.h - d, self.h + d])

    def w_v(self, x=None):
        """(w, v), the downward displacements of apex and top (collective)."""
        xg = gather(self.u if x is None else x)
        return -xg[APEX_Y], -xg[TOP_Y]


def gather(x) -> np.ndarray:
    """The whole vector on every rank."""
    scatter, full = PETSc.Scatter.toAll(x)
    scatter.scatter(x, full, addv=PETSc.InsertMode.INSERT_VALUES, mode=PETSc.ScatterMode.FORWARD)
    out = full.getArray().copy()
    scatter.destroy()
    full.destroy()
    return out
