"""Patient-specific geometry from a topographer's elevation map: biconic + Zernike fits.

Elevation convention (the CSV and every fit here): x, y, z in mm in the frame of
`geometry.py` — x NT, y SI (+y superior), z the height along the optic axis pointing
anteriorly, the anterior apex at z = 0, so the anterior surface has z <= 0 and the posterior
surface z <= -thickness. Devices that export depth (sag, positive away from the apex) must be
negated first; a surface that rises away from its apex is rejected with that hint.

Each surface is fitted in two stages, the way topographers report a "best-fit" reference body
and the elevation above it:

1. a biconic with apex height z0, axes along x and y, apical curvatures c_x = 1/R_x,
   c_y = 1/R_y and asphericity p (as `geometry.Biconic`), by Levenberg–Marquardt (numpy only);
2. Zernike polynomials Z_n^m, n <= order (ANSI/OSA order and normalisation, unit RMS over the
   disk), fitted linearly to the biconic's residual over the data disk (radius = the largest
   radial distance of the data).

The stages are separate because a joint fit is not identifiable: the Zernike terms up to the
order span every polynomial of that degree, so they would absorb the biconic's Taylor terms and
leave R and p undetermined. Two stages make R and p the best-fit biconic's, and they recover an
exactly biconic map to machine precision.

`ElevationFit` has the surface interface of `geometry.CorneaGeometry` (anterior_z, posterior_z,
anterior_normal, thickness_along_normal, limbus_radius_mm, central_thickness_mm), so
`grid.build_grid(fit, params)` meshes a patient's cornea unchanged. Beyond a surface's data
radius (often the posterior one, measured over a smaller zone) its fit is an extrapolation.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from math import comb, factorial
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..inputs import read_rows
from .biconic import Biconic, CorneaGeometry

MAX_ZERNIKE_ORDER = 20      # the monomial expansion below stays accurate to ~1e-9 up to here
CSV_COLUMNS = ("x", "y", "anterior_z", "posterior_z")
_N_BICONIC = 4              # c_x, c_y, p, z0


# ----------------------------------------------------------------------------- Zernike basis

def zernike_indices(order: int) -> list[tuple[int, int]]:
    """(n, m) of every Zernike term with n <= order, in ANSI/OSA single-index order."""
    return [(n, m) for n in range(order + 1) for m in range(-n, n + 1, 2)]


def _validate_order(order) -> int:
    if not isinstance(order, int) or isinstance(order, bool) or not 0 <= order <= MAX_ZERNIKE_ORDER:
        raise InputError("zernike_order", f"an integer 0..{MAX_ZERNIKE_ORDER} is required (got {order!r})")
    return order


@functools.lru_cache(maxsize=None)
def _zernike_monomials(order: int) -> np.ndarray:
    """Coefficients C[t, a, b] of u^a v^b in the t-th Zernike term (unit disk coordinates).

    Monomials make analytic derivatives of any order trivial (`polyder`), which curvature maps
    need; Z_n^m = N R_n^|m|(rho) {cos, sin}(|m| theta) with rho^|m| e^{i|m|theta} = (u + iv)^|m|.
    """
    idx = zernike_indices(order)
    c = np.zeros((len(idx), order + 1, order + 1))
    for t, (n, m) in enumerate(idx):
        am = abs(m)
        norm = math.sqrt(n + 1) if m == 0 else math.sqrt(2 * (n + 1))
        angular = np.zeros((am + 1, am + 1))  # Re (m >= 0) or Im (m < 0) of (u + iv)^|m|
        for b in range(am + 1):
            if (b % 2 == 0) == (m >= 0):
                angular[am - b, b] = comb(am, b) * (-1) ** (b // 2)
        for k in range((n - am) // 2 + 1):
            radial = (-1) ** k * factorial(n - k) / (
                factorial(k) * factorial((n + am) // 2 - k) * factorial((n - am) // 2 - k))
            power = (n - am) // 2 - k  # of (u² + v²)
            for q in range(power + 1):
                a0, b0 = 2 * (power - q), 2 * q
                c[t, a0:a0 + am + 1, b0:b0 + am + 1] += norm * radial * comb(power, q) * angular
    c.setflags(write=False)
    return c


def zernike_design(u, v, order: int) -> np.ndarray:
    """Values of every Zernike term at the unit-disk points (u, v): shape (n_points, n_terms)."""
    u, v = np.ravel(u), np.ravel(v)
    powers = np.arange(order + 1)
    mono = (u[:, None] ** powers)[:, :, None] * (v[:, None] ** powers)[:, None, :]
    c = _zernike_monomials(order)
    return mono.reshape(len(u), -1) @ c.reshape(len(c), -1).T


# ----------------------------------------------------------------------------- biconic part

def _biconic_terms(cx, cy, p, x, y):
    a = cx * x**2 + cy * y**2
    b = cx**2 * x**2 + cy**2 * y**2
    w = np.sqrt(1.0 - p * b)
    return a, b, w, 1.0 + w


def _biconic_sag_derivatives(cx, cy, p, x, y):
    """Sag s and its analytic (s_x, s_y) and (s_xx, s_xy, s_yy) — curvature needs the second."""
    a, b, w, d = _biconic_terms(cx, cy, p, x, y)
    ai = (2 * cx * x, 2 * cy * y)
    bi = (2 * cx**2 * x, 2 * cy**2 * y)
    aii = {(0, 0): 2 * cx, (1, 1): 2 * cy, (0, 1): 0.0}
    bii = {(0, 0): 2 * cx**2, (1, 1): 2 * cy**2, (0, 1): 0.0}
    wi = tuple(-p * bk / (2 * w) for bk in bi)
    grad = tuple(ai[k] / d - a * wi[k] / d**2 for k in range(2))
    hess = []
    for i, j in ((0, 0), (0, 1), (1, 1)):
        wij = -p * bii[i, j] / (2 * w) + p * bi[i] * wi[j] / (2 * w**2)
        hess.append(aii[i, j] / d - (ai[i] * wi[j] + ai[j] * wi[i] + a * wij) / d**2
                    + 2 * a * wi[i] * wi[j] / d**3)
    return a / d, grad, tuple(hess)


def _biconic_model(theta, x, y):
    """Heights z = z0 - s and the Jacobian d z / d(c_x, c_y, p, z0), or None where not real."""
    cx, cy, p, z0 = theta
    if np.min(1.0 - p * (cx**2 * x**2 + cy**2 * y**2)) <= 1e-9:
        return None, None
    a, b, w, d = _biconic_terms(cx, cy, p, x, y)
    dw = (-p * cx * x**2 / w, -p * cy * y**2 / w, -b / (2 * w))
    ds = (x**2 / d - a * dw[0] / d**2, y**2 / d - a * dw[1] / d**2, -a * dw[2] / d**2)
    jac = np.stack([-ds[0], -ds[1], -ds[2], np.ones_like(x)], axis=1)
    return z0 - a / d, jac


def _initial_biconic(x, y, z):
    """Start from the best paraboloid (p = 0, real everywhere) — LM moves p from there."""
    design = np.stack([np.ones_like(x), x**2, y**2], axis=1)
    z0, qx, qy = np.linalg.lstsq(design, z, rcond=None)[0]
    return np.array([-2 * qx, -2 * qy, 0.0, z0])


def fit_biconic(x, y, z, max_iterations: int = 200):
    """Least-squares biconic (c_x, c_y, p, z0) by Levenberg–Marquardt with Marquardt scaling.

    Steps that make the sag imaginary at a data point are rejected like uphill steps, so the
    fit stays a real surface over the data. Zero-residual data converge quadratically.
    """
    theta = _initial_biconic(x, y, z)
    model, jac = _biconic_model(theta, x, y)
    res = z - model
    cost, lam = res @ res, 1e-3
    for _ in range(max_iterations):
        jtj, jtr = jac.T @ jac, jac.T @ res
        scale = np.diag(jtj).copy()
        scale[scale == 0] = 1.0
        step = np.linalg.solve(jtj + lam * np.diag(scale), jtr)
        trial = theta + step
        t_model, t_jac = _biconic_model(trial, x, y)
        t_cost = np.inf if t_model is None else float((z - t_model) @ (z - t_model))
        if t_cost <= cost:
            small = np.all(np.abs(step) <= 1e-14 * (np.abs(theta) + 1e-12))
            theta, jac, res = trial, t_jac, z - t_model
            converged = small or cost - t_cost <= 1e-15 * cost
            cost, lam = t_cost, max(lam / 10, 1e-12)
            if converged:
                break
        else:
            lam *= 10
            if lam > 1e12:
                break
    return theta


# ----------------------------------------------------------------------------- fitted surface

@dataclass(frozen=True)
class FittedSurface:
    """z(x, y) = z0 - biconic sag + sum_t a_t Z_t(x/rho, y/rho), mm; all fields plain numbers
    (hashable, JSON-able), so a geometry holding it keys the mesh cache like Table 1's does."""

    radius_x_mm: float
    radius_y_mm: float
    asphericity: float
    apex_z_mm: float
    zernike_order: int
    zernike_coefficients_mm: tuple          # ANSI order, see zernike_indices
    normalisation_radius_mm: float          # rho: the data disk radius
    rms_mm: float                           # residual of the whole fit over the data
    n_points: int

    @property
    def biconic(self) -> Biconic:
        return Biconic(self.radius_x_mm, self.radius_y_mm, self.asphericity)

    @functools.cached_property
    def _poly(self):
        """Zernike sum as one monomial array and its derivatives, in (u, v) = (x, y)/rho."""
        pz = np.tensordot(np.asarray(self.zernike_coefficients_mm), _zernike_monomials(self.zernike_order), 1)
        der = np.polynomial.polynomial.polyder
        pu, pv = der(pz, axis=0), der(pz, axis=1)
        return pz, pu, pv, der(pu, axis=0), der(pu, axis=1), der(pv, axis=1)

    def _parts(self, x, y, orders: tuple):
        """The derivatives of each order in `orders` (0: z, 1: gradient, 2: hessian), from one
        evaluation of the biconic terms and the monomials."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        cx, cy, p = 1 / self.radius_x_mm, 1 / self.radius_y_mm, self.asphericity
        s, (sx, sy), (sxx, sxy, syy) = _biconic_sag_derivatives(cx, cy, p, x, y)
        rho = self.normalisation_radius_mm
        val = _MonomialSums(x / rho, y / rho, self.zernike_order + 1)
        pz, pu, pv, puu, puv, pvv = self._poly
        parts = []
        for k in orders:
            if k == 0:
                parts.append(self.apex_z_mm - s + val(pz))
            elif k == 1:
                parts.append((-sx + val(pu) / rho, -sy + val(pv) / rho))
            else:
                parts.append((-sxx + val(puu) / rho**2, -sxy + val(puv) / rho**2, -syy + val(pvv) / rho**2))
        return tuple(parts)

    def z(self, x, y):
        """Height along the optic axis (mm, anterior positive)."""
        return self._parts(x, y, (0,))[0]

    def gradient(self, x, y):
        """(dz/dx, dz/dy), analytic."""
        return self._parts(x, y, (1,))[0]

    def hessian(self, x, y):
        """(z_xx, z_xy, z_yy), analytic, 1/mm — what curvature maps are made of."""
        return self._parts(x, y, (2,))[0]

    def gradient_and_hessian(self, x, y):
        """(gradient, hessian) from one evaluation of the terms (a power map needs both)."""
        return self._parts(x, y, (1, 2))

    def sag(self, x, y):
        """Depth below the fitted apex plane z0 (positive away from the apex), as Biconic.sag."""
        return self.apex_z_mm - self.z(x, y)

    def sag_gradient(self, x, y):
        gx, gy = self.gradient(x, y)
        return -gx, -gy


class _MonomialSums:
    """Σ c[i, j] u^i v^j at every point (u, v), for several c: numpy's polyval2d, but with the
    powers computed once and the sum as one matrix product (polyval2d's Horner scheme in two
    variables builds a temporary array per degree: 5x slower on a power map's 161² points)."""

    def __init__(self, u, v, n: int):
        self.shape = np.shape(u)
        self.U = np.vander(np.ravel(u), n, increasing=True)  # (points, n): u^0 ... u^(n-1)
        self.V = np.vander(np.ravel(v), n, increasing=True)

    def __call__(self, c):
        a, b = c.shape
        return np.einsum("pb,pb->p", self.U[:, :a] @ c, self.V[:, :b]).reshape(self.shape)


def fit_surface(x, y, z, zernike_order: int = 8, field: str = "z") -> FittedSurface:
    """Biconic (LM) then Zernike (linear least squares) fit of heights z at scattered (x, y).

    `field` names the data in errors (e.g. the CSV column)."""
    order = _validate_order(zernike_order)
    x, y, z = (np.ravel(np.asarray(a, float)) for a in (x, y, z))
    if not (len(x) == len(y) == len(z)):
        raise InputError(field, "x, y and z must have the same number of points")
    if not np.all(np.isfinite(x) & np.isfinite(y) & np.isfinite(z)):
        raise InputError(field, "every coordinate must be a finite number")
    need = 2 * (_N_BICONIC + len(zernike_indices(order)))  # overdetermined: the RMS means something
    if len(x) < need:
        raise InputError(field, f"{len(x)} points; at least {need} are needed for zernike_order {order}")
    rho = float(np.max(np.hypot(x, y)))
    if rho <= 0:
        raise InputError(field, "the points must span a disk around the optic axis")
    cx, cy, p, z0 = fit_biconic(x, y, z)
    if not (cx > 0 and cy > 0):
        raise InputError(field, "the surface must curve back away from its apex (z decreasing, "
                         "z pointing anteriorly); negate data exported as depth/sag")
    a, _, _, d = _biconic_terms(cx, cy, p, x, y)
    residual = z - (z0 - a / d)
    design = zernike_design(x / rho, y / rho, order)
    coef = np.linalg.lstsq(design, residual, rcond=None)[0]
    rms = float(np.sqrt(np.mean((residual - design @ coef) ** 2)))
    return FittedSurface(float(1 / cx), float(1 / cy), float(p), float(z0), order,
                         tuple(float(a) for a in coef), rho, rms, len(x))


# ----------------------------------------------------------------------------- the geometry

@dataclass(frozen=True)
class ElevationFit:
    """A patient's cornea from elevation data, with CorneaGeometry's surface interface.

    The column construction (`thickness_along_normal`, `anterior_normal`) and
    `apex_elevation_mm` are CorneaGeometry's own functions, borrowed, so a patient mesh is
    built exactly as the Table 1 mesh is; they use only the methods defined here.
    """

    anterior: FittedSurface
    posterior: FittedSurface
    limbus_radius_mm: float
    source: str = ""

    def __post_init__(self):
        r = self.limbus_radius_mm
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise InputError("diameter_mm", f"must be a finite number > 0 (got {r!r})")
        for side, surface in (("anterior_z", self.anterior), ("posterior_z", self.posterior)):
            if r >= surface.biconic.max_radius_mm():
                raise InputError(side, f"the fitted biconic stops being real at r = "
                                 f"{surface.biconic.max_radius_mm():.3f} mm, inside the limbus r = {r:.3f} mm")
        if not self.central_thickness_mm > 0:
            raise InputError("posterior_z", "the posterior surface must lie behind the anterior one "
                             f"(central thickness {self.central_thickness_mm:.4f} mm)")

    @property
    def diameter_mm(self) -> float:
        return 2.0 * self.limbus_radius_mm

    @property
    def central_thickness_mm(self) -> float:
        """Apex-to-posterior distance on the optic axis (mm); the column Newton start value."""
        return float(self.anterior.z(0.0, 0.0) - self.posterior.z(0.0, 0.0))

    def anterior_z(self, x, y):
        return self.anterior.z(x, y)

    def posterior_z(self, x, y):
        return self.posterior.z(x, y)

    anterior_normal = CorneaGeometry.anterior_normal
    thickness_along_normal = CorneaGeometry.thickness_along_normal
    apex_elevation_mm = CorneaGeometry.apex_elevation_mm


def read_elevation_csv(path) -> dict[str, np.ndarray]:
    """Columns x, y, anterior_z, posterior_z (mm) as float arrays; posterior_z may be blank or
    NaN where unmeasured, nothing else may. Extra columns are ignored."""
    path = Path(path)
    rows = read_rows(path, "elevation_csv")
    if not rows:
        raise InputError("elevation_csv", f"{path} is empty: a header row {','.join(CSV_COLUMNS)} is required")
    header = [h.strip().lower() for h in rows[0]]
    columns = {}
    for name in CSV_COLUMNS:
        if name not in header:
            raise InputError(name, f"missing column; the header must contain {', '.join(CSV_COLUMNS)}")
        k = header.index(name)
        columns[name] = np.array([_number(r[k] if k < len(r) else "", name, line)
                                  for line, r in enumerate(rows[1:], start=2)], dtype=float)
    for name in CSV_COLUMNS[:3]:
        bad = np.flatnonzero(~np.isfinite(columns[name]))
        if len(bad):
            raise InputError(name, f"line {bad[0] + 2}: a finite number is required "
                             "(only posterior_z may be blank or NaN)")
    if np.any(np.isinf(columns["posterior_z"])):
        raise InputError("posterior_z", "must be a finite number, blank or NaN")
    return columns


def _number(cell: str, column: str, line: int) -> float:
    cell = cell.strip()
    if cell == "":
        return math.nan
    try:
        return float(cell)
    except ValueError:
        raise InputError(column, f"line {line}: {cell!r} is not a number") from None


def fit_elevation_csv(path, zernike_order: int = 8, diameter_mm: float | None = None) -> ElevationFit:
    """Fit both surfaces of an elevation CSV; the limbus diameter defaults to the anterior
    data's (the mesh must not extrapolate the surface it is loaded on)."""
    data = read_elevation_csv(path)
    x, y = data["x"], data["y"]
    anterior = fit_surface(x, y, data["anterior_z"], zernike_order, field="anterior_z")
    measured = np.isfinite(data["posterior_z"])
    posterior = fit_surface(x[measured], y[measured], data["posterior_z"][measured], zernike_order,
                            field="posterior_z")
    rho = anterior.normalisation_radius_mm
    if diameter_mm is None:
        diameter_mm = 2 * rho
    if not (isinstance(diameter_mm, (int, float)) and 0 < diameter_mm <= 2 * rho * (1 + 1e-9)):
        raise InputError("diameter_mm", f"must be in (0, {2 * rho:.3f}] mm, the anterior data diameter "
                         f"(got {diameter_mm!r})")
    return ElevationFit(anterior, posterior, 0.5 * float(diameter_mm), str(path))
