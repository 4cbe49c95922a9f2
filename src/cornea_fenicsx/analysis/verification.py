"""Analytic reference for the ECM (pure numpy): a thick-walled sphere of the decoupled
Mooney-Rivlin material under internal pressure, and the spherical cap that is a sector of it.

The sphere deforms radially, R -> r(R), with principal stretches lambda_r = r'(R) and
lambda_theta = lambda_phi = r/R. Stationarity of

    Pi[r] = int_{R_i}^{R_o} W(r', r/R, r/R) 4 pi R^2 dR - p (4/3) pi r(R_i)^3

(W the strain energy in principal stretches, the follower pressure p on the inner surface) gives
the radial equilibrium and its boundary conditions

    d/dR (R^2 W_1) = 2 R W_2,     W_1(R_o) = 0,     W_1(R_i) = -p (r_i / R_i)^2,

W_1 = dW/dlambda_r, W_2 = dW/dlambda_theta (nominal principal stresses). Written for
y = (r, lambda_r) it is the first-order system r' = lambda_r,

    lambda_r' = [2 (W_2 - W_1) / R - (W_12 + W_13)(lambda_r - lambda_theta) / R] / W_11,

integrated here from the traction-free outer surface inwards with classical RK4: given the
outer hoop stretch lambda_o = r_o/R_o, W_1(R_o) = 0 fixes lambda_r there (a scalar Newton
solve), and the inner boundary condition then *gives* the pressure. So p(lambda_o) needs no
shooting; lambda_o(p) is one scalar root find on top. The second derivatives W_ij come from a
complex-step derivative of the analytic W_i (exact to round-off). The two independent radial
solutions of the linearised problem are powers of R (Lame: A R + B / R^2) for every K/mu, so
the integration is not stiff even in the nearly incompressible limit; 300 RK4 steps give
~1e-10 relative accuracy at K/mu = 100 and ~1e-8 at K/mu = 5e4 (checked against 2000 steps,
tests/fem/test_accuracy.py).

Ellipticity: with mu2 < 0 (the paper's Table 2) the matrix loses strong ellipticity near an
equibiaxial stretch of 1.035 and the inflated sphere's BVP loses uniqueness; the verification
therefore uses mu2 >= 0 (mu1 > 0, mu2 >= 0 makes the isochoric part polyconvex).
"""

from __future__ import annotations

import numpy as np

from ..constitutive.mooney_rivlin import mr_principal_stress
from ..geometry.biconic import CorneaGeometry


def _cstep(f, x, h=1e-30):
    """df/dx by the complex step (f analytic, x real array)."""
    return np.imag(f(x + 1j * h)) / h


class ThickSphere:
    """Inflation of a thick sphere R_i <= R <= R_o of the decoupled MR material."""

    def __init__(self, inner_radius_mm, outer_radius_mm, mu1, mu2, K, steps: int = 300):
        if not 0 < inner_radius_mm < outer_radius_mm:
            raise ValueError("need 0 < R_i < R_o")
        self.Ri, self.Ro = float(inner_radius_mm), float(outer_radius_mm)
        self.mu1, self.mu2, self.K = float(mu1), float(mu2), float(K)
        self.steps = int(steps)

    # principal nominal stresses and tangents at (lambda_r, lambda_t, lambda_t)
    def _W1(self, lr, lt):
        return mr_principal_stress(lr, lt, lt, self.mu1, self.mu2, self.K)

    def _W2(self, lr, lt):
        return mr_principal_stress(lt, lr, lt, self.mu1, self.mu2, self.K)

    def _rhs(self, R, r, lr):
        lt = r / R
        W1, W2 = self._W1(lr, lt), self._W2(lr, lt)
        W11 = _cstep(lambda x: self._W1(x, lt), lr)
        W1t = _cstep(lambda x: self._W1(lr, x), lt)  # = W_12 + W_13 (both hoop stretches)
        dlr = (2 * (W2 - W1) / R - W1t * (lr - lt) / R) / W11
        return lr, dlr

    def _radial_stretch_free(self, lt):
        """lambda_r with W_1(lambda_r, lt, lt) = 0 (traction-free outer surface), by Newton."""
        lr = 1.0 / lt**2
        for _ in range(60):
            g = self._W1(lr, lt)
            step = g / _cstep(lambda x: self._W1(x, lt), lr)
            lr = lr - step
            if np.all(np.abs(step) < 1e-15 * np.abs(lr)):
                break
        return lr

    def profile(self, outer_stretch, steps: int | None = None):
        """Integrate inwards for the outer hoop stretch(es) lambda_o. Returns R (n+1,) from R_o
        to R_i and r, lambda_r of shape (n+1, *lambda_o.shape)."""
        lo = np.asarray(outer_stretch, dtype=float)
        n = self.steps if steps is None else int(steps)
        R = np.linspace(self.Ro, self.Ri, n + 1)
        h = R[1] - R[0]
        r, lr = lo * self.Ro, self._radial_stretch_free(lo)
        rs, lrs = [r], [lr]
        for k in range(n):
            Rk = R[k]
            k1 = self._rhs(Rk, r, lr)
            k2 = self._rhs(Rk + h / 2, r + h / 2 * k1[0], lr + h / 2 * k1[1])
            k3 = self._rhs(Rk + h / 2, r + h / 2 * k2[0], lr + h / 2 * k2[1])
            k4 = self._rhs(Rk + h, r + h * k3[0], lr + h * k3[1])
            r = r + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            lr = lr + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            rs.append(r)
            lrs.append(lr)
        return R, np.array(rs), np.array(lrs)

    def pressure(self, outer_stretch, steps: int | None = None):
        """Internal pressure p (MPa) at the outer hoop stretch(es) lambda_o = r_o / R_o."""
        _, r, lr = self.profile(outer_stretch, steps)
        lt = r[-1] / self.Ri
        return -self._W1(lr[-1], lt) / lt**2

    def outer_stretch(self, pressure_MPa, steps: int | None = None, tol: float = 1e-12):
        """lambda_o at internal pressure p (vectorised secant iteration from the linear guess,
        converged when the change of lambda_o - 1 is below tol relative). Only below the
        pressure maximum (limit point) of the inflation curve; NaN where p is above it."""
        p = np.atleast_1d(np.asarray(pressure_MPa, dtype=float))
        x0 = 1.0 + self.linear_outer_displacement(p) / self.Ro
        x1 = 1.0 + 1.02 * (x0 - 1.0)
        f0, f1 = self.pressure(x0, steps) - p, self.pressure(x1, steps) - p
        for _ in range(40):
            with np.errstate(invalid="ignore", divide="ignore"):
                x2 = np.where(f1 == f0, x1, x1 - f1 * (x1 - x0) / (f1 - f0))
            x2 = np.where(np.isfinite(x2), x2, np.nan)
            x0, f0, x1 = x1, f1, x2
            if np.all(~np.isfinite(x1) | (np.abs(x1 - x0) <= tol * np.abs(x1 - 1.0))):
                break
            f1 = self.pressure(x1, steps) - p
        return x1 if np.ndim(pressure_MPa) else float(x1[0])

    def outer_displacement(self, pressure_MPa, steps: int | None = None):
        """Radial displacement of the outer surface u_o = (lambda_o - 1) R_o (mm)."""
        return (self.outer_stretch(pressure_MPa, steps) - 1.0) * self.Ro

    def linear_outer_displacement(self, pressure_MPa):
        """Lame's small-strain solution u(R_o), bulk modulus K, shear modulus mu1 + mu2."""
        K, mu = self.K, self.mu1 + self.mu2
        ratio = (self.Ro / self.Ri) ** 3
        A = np.asarray(pressure_MPa, dtype=float) / (3 * K * (ratio - 1))
        return A * self.Ro * (1 + 3 * K / (4 * mu))


def spherical_cap_geometry(outer_radius_mm: float = 7.5, thickness_mm: float = 2.0,
                           diameter_mm: float = 10.6) -> CorneaGeometry:
    """A CorneaGeometry that is a cap of the concentric spheres R_o (anterior) and R_o - t
    (posterior): equal radii, asphericity p = 1 on both surfaces. Its anterior normals pass
    through the common centre, so the node columns are radial and the limbus face is a cone
    (planar facets through the centre): with the 'roller' limbus the cap is a sector of the
    full thick sphere."""
    Ri = outer_radius_mm - thickness_mm
    return CorneaGeometry(central_thickness_mm=thickness_mm, diameter_mm=diameter_mm,
                          anterior_radius_steep_mm=outer_radius_mm, anterior_radius_flat_mm=outer_radius_mm,
                          anterior_asphericity=1.0, posterior_radius_steep_mm=Ri,
                          posterior_radius_flat_mm=Ri, posterior_asphericity=1.0)


def observed_order(h, e):
    """Pairwise observed orders log(e_k/e_{k+1}) / log(h_k/h_{k+1})."""
    h, e = np.asarray(h, float), np.abs(np.asarray(e, float))
    return np.log(e[:-1] / e[1:]) / np.log(h[:-1] / h[1:])


def richardson(h, u):
    """Generalised Richardson extrapolation from three meshes (any ratios): u_k = u* + C h_k^q.

    Returns (u_star, q, C); q is found by bisection on the ratio (u1-u2)/(u2-u3), which for
    h1 > h2 > h3 is monotone in q. Raises ValueError if the three values are not monotone
    (no asymptotic convergence to extrapolate)."""
    h, u = np.asarray(h, float), np.asarray(u, float)
    order = np.argsort(-h)
    h, u = h[order], u[order]
    d1, d2 = u[0] - u[1], u[1] - u[2]
    if d1 == 0 or d2 == 0 or np.sign(d1) != np.sign(d2):
        raise ValueError(f"not monotone: {u}")
    target = d1 / d2

    def g(q):
        return (h[0] ** q - h[1] ** q) / (h[1] ** q - h[2] ** q) - target

    lo, hi = 1e-3, 20.0
    if g(lo) * g(hi) > 0:
        raise ValueError(f"no order in (0, 20] fits {u} on {h}")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if g(lo) * g(mid) <= 0:
            hi = mid
        else:
            lo = mid
    q = 0.5 * (lo + hi)
    C = d2 / (h[1] ** q - h[2] ** q)
    return float(u[2] - C * h[2] ** q), float(q), float(C)


# -- the finite-element side (dolfinx; imported lazily) -----------------------------------------
def spherical_cap_model(n_meridian: int, n_layers: int, element: str, matrix, comm=None,
                        geometry: CorneaGeometry | None = None, symmetry: str = "quarter"):
    """ecm-only CorneaModel of the spherical cap with the 'roller' limbus (a sector of the
    thick sphere). Quarter by default: its symmetry planes also remove the rigid rotation about
    the axis, which the roller alone leaves only weakly restrained."""
    from ..constitutive.materials import Materials
    from ..fem.mesh import create
    from ..fem.model import CorneaModel
    from ..fem.parameters import ModelParameters
    from ..geometry.grid import MeshParameters

    geometry = spherical_cap_geometry() if geometry is None else geometry
    cm = create(geometry, MeshParameters(n_meridian, n_layers, symmetry), comm)
    return CorneaModel(cm, Materials(matrix=matrix), ModelParameters("ecm-only", element), limbus="roller")


def solve_pressures(model, pressures_MPa, newton_options=None, max_substeps: int = 64):
    """Newton through increasing internal pressures (MPa); returns (apex displacements, total
    Newton iterations). The apex displacement of the cap is the outer radial displacement."""
    from ..solvers.newton import NewtonSolver
    from ..solvers.newton_options import NewtonOptions
    from ..solvers.stepping import ramp

    opts = newton_options or NewtonOptions(rtol=1e-9, atol=1e-10)
    out = []

    def set_p(p):
        model.pressure.value = p

    with NewtonSolver(model, opts) as solver:
        records = ramp(list(pressures_MPa), set_p, solver, max_substeps=max_substeps,
                       on_level=lambda rec: out.append(model.apex_displacement_mm()))
    return np.array(out), sum(r.iterations for r in records)


def linear_apex_response(model, pressure_MPa: float) -> float:
    """Apex displacement per unit pressure of the problem linearised at u = 0 (one LU solve).
    Take pressure_MPa << mu: the follower load's own stiffness is O(p / mu) (1 % at p = mu/100)."""
    from petsc4py import PETSc

    model.pressure.value = pressure_MPa
    x, b, J = model.create_vector(), model.create_vector(), model.create_matrix()
    x.set(0.0)
    model.residual(x, b)
    model.jacobian(x, J)
    ksp = PETSc.KSP().create(model.cmesh.comm)
    ksp.setOperators(J)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    dx = x.duplicate()
    ksp.solve(b, dx)
    x.axpy(-1.0, dx)
    model.set_state(x)
    u = model.apex_displacement_mm()
    for obj in (ksp, x, b, J, dx):
        obj.destroy()
    return u / pressure_MPa
