"""A test double with a bifurcation and no limit point: a straight two-bar column of the
project's truss element, braced at mid-height by a grounded lateral spring, pushed down at its
top (the von Mises double's machinery, `_von_mises.py`, on another structure).

Nodes: 0 the base (0, 0, 0), fixed; 1 mid-height (0, L, 0), free in x and y; 2 the top
(0, 2L, 0), free in y; 3 unused (fixed). Bars 0–1, 1–2 (area A, law P = E(λ − 1)); at node 1
a linear spring k x₁ acting along x alone (not a truss: a truss to an anchor would tilt as
node 1 sinks and push it sideways, an imperfection that blurs the bifurcation). On the
straight path both bars carry −p, so l = L (1 − p/(EA)), and node 1's lateral stiffness is
k − 2p/l: it vanishes at

    p_cr = k L / (2 + k L/(EA)),

where one eigenvalue of the tangent crosses zero while the load keeps rising (the column
buckles sideways: a bifurcation; the straight path goes on, unstable)."""

from __future__ import annotations

import numpy as np

from _von_mises import VonMisesTruss


class BracedColumn(VonMisesTruss):
    def __init__(self, comm, L=10.0, a=10.0, A=1.0, E=1000.0, k=1.0):
        super().__init__(comm)
        self.L_bar, self.A, self.E, self.k = L, A, E, k
        self.X = np.array([[0, 0, 0], [0, L, 0], [0, 2 * L, 0], [-a, L, 0]], dtype=float)
        self.ends = np.array([[0, 1], [1, 2]])
        self.L = np.linalg.norm(self.X[self.ends[:, 1]] - self.X[self.ends[:, 0]], axis=1)
        self.areas = np.array([A, A])
        self.moduli = np.array([E, E])
        self.free = np.array([3, 4, 7])  # node 1 x, y; node 2 y
        self.fixed = np.setdiff1d(np.arange(12), self.free)
        self.load_row = 7

    def _assemble(self, xg, want_tangent):
        R, K = super()._assemble(xg, want_tangent)
        R[3] += self.k * xg[3]
        if K is not None:
            K[3, 3] += self.k
        return R, K

    def critical_load(self) -> float:
        return self.k * self.L_bar / (2.0 + self.k * self.L_bar / (self.E * self.A))
