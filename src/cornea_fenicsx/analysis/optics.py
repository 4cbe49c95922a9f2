"""Clinical optics of the anterior corneal surface: axial and tangential power maps, Sim-K, Kmax.

The surface comes as a point cloud (x, y, z) in mm — anterior grid nodes, reference or
deformed, any scattered sampling — in the frame of `geometry.py` (x NT, y SI, z the optic axis
pointing anteriorly). It is fitted with a biconic + Zernike height function
(`topography.fit_surface`: the biconic takes the bulk exactly, Zernike the rest), whose
analytic first and second derivatives give the curvatures. The default Zernike order 10 keeps
features down to ~1 mm (a 30 µm, σ = 1 mm bump peaks within 0.05 mm of its place but ~4 D
below its true power, with faint rings around it); raise it (<= 20) for sharper cones.

Maps are centred, by default, on the apex: the point where the fitted surface's tangent plane
is perpendicular to z (∇z = 0), the point a topographer aligns on (a Placido reflex sits where
the surface is normal to the instrument axis). The reference axis is the parallel to z through
it. Axial curvature needs this: about an axis the surface is not normal to, sin θ / r diverges
like z_r(0)/r near the centre (a 30 µm bump 1 mm off-axis already gives > 100 D there). With
symmetric data the apex is x = y = 0; `centre=(x, y)` forces another axis, e.g. the optic axis.

Curvatures are those of the meridional profile g(r) = z(c + r (cos φ, sin φ)) about the centre c:

* axial (sagittal) curvature  κ_a = sin θ / r = -g' / (r √(1 + g'²)): one over the distance
  along the profile normal to the optic axis (the classical "axial power" map);
* tangential (instantaneous) curvature  κ_t = -g'' / (1 + g'²)^{3/2}.

At the apex (r = 0) both maps take the meridian mean -(z_xx + z_yy)/2. Keratometric power is
P = (n_k − 1)/R with n_k = 1.3375 and R in metres, i.e. P [D] = 337.5 κ [1/mm].

Conventions (as topographers report them):

* Sim-K uses the axial map on the ring of the 3 mm zone (diameter 3 mm): the power of a
  meridian φ is the mean of its two semi-meridians, P(φ) = ½[P_a(1.5, φ) + P_a(1.5, φ + 180°)],
  sampled every 0.1°; K_steep is the largest, K_flat the meridian 90° away; astigmatism =
  K_steep − K_flat at the steep axis. Axes in degrees in [0, 180), 0° = +x (NT), 90° = +y (SI)
  (TABO, counter-clockwise viewed from the front). On an aspheric surface the ring power
  differs from the apical one (for a conic meridian κ_a = 1/√(R² + (1 − p) r²)); the apical
  principal powers are reported separately (`apical_powers`). Steep means more power: Table 1's
  "steep" NT meridian has the larger radius (7.56 mm), so optically SI (7.41 mm) is steep.
* Kmax is the largest tangential power inside the central 8 mm zone around the apex, which
  locates a cone best (the axial map smears a cone's peak towards the periphery); for a device
  that reports the axial maximum use `kmax(surface, kind="axial")`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError
from ..geometry.grid import SYMMETRIES
from ..geometry.topography import FittedSurface, fit_surface

KERATOMETRIC_INDEX = 1.3375
POWER_KINDS = ("axial", "tangential")
_APEX_RADIUS_MM = 1e-9


def keratometric_power_D(curvature_per_mm):
    """Dioptres from curvature in 1/mm: (n_k − 1) / R[m] = 337.5 κ[1/mm]."""
    return (KERATOMETRIC_INDEX - 1.0) * 1000.0 * np.asarray(curvature_per_mm)


# ----------------------------------------------------------------------------- fitting

def _mirror(x, y, z, symmetry):
    """Complete half (x >= 0) or quarter (x, y >= 0) data by reflection, so the Zernike fit
    sees the whole disk; points on a symmetry plane are not duplicated."""
    scale = 1e-9 * max(1.0, float(np.max(np.abs(np.concatenate([x, y])))))
    planes = {"full": (), "half": (0,), "quarter": (0, 1)}[symmetry]
    for axis in planes:
        c = (x, y)[axis]
        if np.any(c < -scale):
            raise InputError("symmetry", f"'{symmetry}' data must have {'xy'[axis]} >= 0")
        off = c > scale
        mx, my = (-x[off], y[off]) if axis == 0 else (x[off], -y[off])
        x, y, z = np.concatenate([x, mx]), np.concatenate([y, my]), np.concatenate([z, z[off]])
    return x, y, z


def at_highest_order(fit, highest_order: int = 10):
    """fit(order) with the highest Zernike order (<= highest_order) the points allow: a coarse
    mesh gets a smoother, still overdetermined fit. The InputError of too few points (it names
    them) is raised on at order 2; any other at once."""
    for order in range(highest_order, 2, -1):
        try:
            return fit(order)
        except InputError as err:
            if "points" not in str(err):
                raise
    return fit(2)


def fit_anterior_surface(points_mm, zernike_order: int = 10, symmetry: str = "full") -> FittedSurface:
    """Biconic + Zernike fit of an anterior point cloud, shape (n, 3) in mm; `symmetry`
    ('full' | 'half' | 'quarter', as MeshParameters) mirrors reduced-model data first."""
    pts = np.asarray(points_mm, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError("points_mm", f"an (n, 3) array of x, y, z in mm is required (got shape {pts.shape})")
    if symmetry not in SYMMETRIES:
        raise InputError("symmetry", f"must be one of {', '.join(SYMMETRIES)} (got {symmetry!r})")
    x, y, z = _mirror(*pts.T, symmetry)
    return fit_surface(x, y, z, zernike_order, field="points_mm")


def anterior_points(grid, positions_mm=None) -> np.ndarray:
    """The anterior-surface nodes (s = N_L) of a structured grid, reference or at the given
    node positions (grid order, e.g. grid.nodes + displacement)."""
    pts = grid.nodes if positions_mm is None else np.asarray(positions_mm, float)
    if pts.shape != grid.nodes.shape:
        raise InputError("positions_mm", f"shape {grid.nodes.shape} (grid order) is required (got {pts.shape})")
    return pts[grid.node_ijs[:, 2] == grid.params.n_layers]


# ----------------------------------------------------------------------------- curvature

def _validate_kind(kind):
    if kind not in POWER_KINDS:
        raise InputError("kind", f"must be one of {', '.join(POWER_KINDS)} (got {kind!r})")


def apex_mm(surface: FittedSurface, iterations: int = 50) -> tuple[float, float]:
    """(x, y) of the apex, where ∇z = 0, by Newton's method from the optic axis."""
    p = np.zeros(2)
    for _ in range(iterations):
        g = np.array(surface.gradient(p[0], p[1]), dtype=float)
        zxx, zxy, zyy = (float(h) for h in surface.hessian(p[0], p[1]))
        hess = np.array([[zxx, zxy], [zxy, zyy]])
        if not (zxx < 0 and np.linalg.det(hess) > 0):
            break  # not convex here: no apex to converge to
        step = np.linalg.solve(hess, g)
        p = p - step
        if np.hypot(*step) < 1e-13:
            if np.hypot(*p) < surface.normalisation_radius_mm:
                return float(p[0]), float(p[1])
            break
    raise InputError("points_mm", "the fitted surface has no apex (a point with ∇z = 0, curving back "
                     "in every direction) inside the data; pass centre=(x, y) explicitly")


def _centre(surface, centre) -> tuple[float, float]:
    if isinstance(centre, str):
        if centre == "apex":
            return apex_mm(surface)
        raise InputError("centre", f"'apex' or an (x, y) pair in mm is required (got {centre!r})")
    try:
        cx, cy = (float(c) for c in centre)
    except (TypeError, ValueError):
        raise InputError("centre", f"'apex' or an (x, y) pair in mm is required (got {centre!r})") from None
    if not (np.isfinite(cx) and np.isfinite(cy)):
        raise InputError("centre", f"'apex' or a finite (x, y) pair in mm is required (got {centre!r})")
    return cx, cy


def curvature_per_mm(surface: FittedSurface, x, y, kind: str = "axial", centre="apex"):
    """Axial or tangential curvature (1/mm) of the meridional profile at (x, y)."""
    return curvatures_per_mm(surface, x, y, (kind,), centre)[kind]


def curvatures_per_mm(surface: FittedSurface, x, y, kinds=POWER_KINDS, centre="apex") -> dict:
    """{kind: curvature_per_mm} for each of `kinds`, from one evaluation of the surface's
    derivatives (most of a map's cost)."""
    for kind in kinds:
        _validate_kind(kind)
    x0, y0 = _centre(surface, centre)
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    dx, dy = x - x0, y - y0
    r = np.hypot(dx, dy)
    apex = r < _APEX_RADIUS_MM
    rr = np.where(apex, 1.0, r)
    c, s = np.where(apex, 1.0, dx / rr), np.where(apex, 0.0, dy / rr)
    (zx, zy), (zxx, zxy, zyy) = surface.gradient_and_hessian(x, y)
    g1 = zx * c + zy * s
    at_apex = -0.5 * (zxx + zyy)
    out = {}
    for kind in kinds:
        if kind == "axial":
            kappa = -g1 / (rr * np.sqrt(1.0 + g1**2))
        else:
            kappa = -(zxx * c**2 + 2 * zxy * c * s + zyy * s**2) / (1.0 + g1**2) ** 1.5
        out[kind] = np.where(apex, at_apex, kappa)
    return out


def power_D(surface: FittedSurface, x, y, kind: str = "axial", centre="apex"):
    """Keratometric axial or tangential power (D) at (x, y)."""
    return keratometric_power_D(curvature_per_mm(surface, x, y, kind, centre))


@dataclass(frozen=True, eq=False)
class PowerMap:
    """A power map on a square grid: power_D[iy, ix] at (x_mm[ix], y_mm[iy]), NaN off the zone;
    curvatures about the axis through (centre_x_mm, centre_y_mm)."""

    kind: str
    x_mm: np.ndarray
    y_mm: np.ndarray
    power_D: np.ndarray
    centre_x_mm: float
    centre_y_mm: float


def _positive(value, field):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise InputError(field, f"must be a number > 0 (got {value!r})")
    return float(value)


def power_map(surface: FittedSurface, kind: str = "axial", diameter_mm: float | None = None,
              n_samples: int = 161, centre="apex") -> PowerMap:
    """Power on an n × n square grid over the data disk, or the central zone of diameter_mm
    around the centre (never beyond the data: a Zernike fit does not extrapolate)."""
    return power_maps(surface, (kind,), diameter_mm, n_samples, centre)[kind]


def power_maps(surface: FittedSurface, kinds=POWER_KINDS, diameter_mm: float | None = None,
               n_samples: int = 161, centre="apex") -> dict:
    """{kind: power_map(surface, kind, ...)} for each of `kinds`, on one grid with one
    evaluation of the surface's derivatives."""
    for kind in kinds:
        _validate_kind(kind)
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 2:
        raise InputError("n_samples", f"an integer >= 2 is required (got {n_samples!r})")
    x0, y0 = _centre(surface, centre)
    rho = surface.normalisation_radius_mm
    if diameter_mm is None:
        mx, my, half = 0.0, 0.0, rho
    else:
        mx, my, half = x0, y0, 0.5 * _positive(diameter_mm, "diameter_mm")
    tx, ty = mx + np.linspace(-half, half, n_samples), my + np.linspace(-half, half, n_samples)
    x, y = np.meshgrid(tx, ty)
    inside = (np.hypot(x, y) <= rho * (1 + 1e-12)) & (np.hypot(x - mx, y - my) <= half * (1 + 1e-12))
    kappa = curvatures_per_mm(surface, x[inside], y[inside], kinds, (x0, y0))  # (the corners need none)
    maps = {}
    for kind in kinds:
        p = np.full(x.shape, np.nan)
        p[inside] = keratometric_power_D(kappa[kind])
        maps[kind] = PowerMap(kind, tx, ty, p, x0, y0)
    return maps


# ----------------------------------------------------------------------------- indices

@dataclass(frozen=True)
class SimK:
    """Simulated keratometry: meridian powers (D) and axes (degrees, TABO) on the zone ring."""

    steep_D: float
    flat_D: float
    steep_axis_deg: float
    flat_axis_deg: float
    astigmatism_D: float
    zone_diameter_mm: float
    centre_x_mm: float
    centre_y_mm: float

    @property
    def mean_D(self) -> float:
        return 0.5 * (self.steep_D + self.flat_D)


def meridian_powers_D(surface: FittedSurface, zone_diameter_mm: float = 3.0, n_meridians: int = 1800,
                      centre="apex"):
    """(axes in degrees [0, 180), axial power of each meridian on the zone ring in D, centre):
    each meridian's power is the mean of its two semi-meridians."""
    radius = 0.5 * _positive(zone_diameter_mm, "zone_diameter_mm")
    if isinstance(n_meridians, bool) or not isinstance(n_meridians, int) or n_meridians < 4 or n_meridians % 2:
        raise InputError("n_meridians", f"an even integer >= 4 is required (got {n_meridians!r})")
    x0, y0 = _centre(surface, centre)
    if np.hypot(x0, y0) + radius > surface.normalisation_radius_mm * (1 + 1e-9):
        raise InputError("zone_diameter_mm", "the zone ring must lie inside the data disk of diameter "
                         f"{2 * surface.normalisation_radius_mm:.3f} mm")
    axes = np.arange(n_meridians) * (180.0 / n_meridians)
    phi = np.radians(np.concatenate([axes, axes + 180.0]))
    p = power_D(surface, x0 + radius * np.cos(phi), y0 + radius * np.sin(phi), "axial", (x0, y0))
    return axes, 0.5 * (p[:n_meridians] + p[n_meridians:]), (x0, y0)


def sim_k(surface: FittedSurface, zone_diameter_mm: float = 3.0, n_meridians: int = 1800,
          centre="apex") -> SimK:
    """Sim-K: the steepest meridian on the zone ring and the one 90° away."""
    axes, p, (x0, y0) = meridian_powers_D(surface, zone_diameter_mm, n_meridians, centre)
    k = int(np.argmax(p))
    f = (k + n_meridians // 2) % n_meridians
    return SimK(float(p[k]), float(p[f]), float(axes[k]), float(axes[f]), float(p[k] - p[f]),
                float(zone_diameter_mm), x0, y0)


@dataclass(frozen=True)
class KMax:
    """The maximum power (D) within a central zone and where it is (mm)."""

    power_D: float
    x_mm: float
    y_mm: float
    kind: str
    zone_diameter_mm: float


def kmax(surface: FittedSurface, kind: str = "tangential", zone_diameter_mm: float = 8.0,
         step_mm: float = 0.05, centre="apex") -> KMax:
    """Largest power on a step_mm grid over the zone around the centre (within the data)."""
    radius = 0.5 * _positive(zone_diameter_mm, "zone_diameter_mm")
    n = 2 * int(np.ceil(radius / _positive(step_mm, "step_mm"))) + 1
    m = power_map(surface, kind, 2 * radius, n, centre)
    iy, ix = np.unravel_index(np.nanargmax(m.power_D), m.power_D.shape)
    return KMax(float(m.power_D[iy, ix]), float(m.x_mm[ix]), float(m.y_mm[iy]), kind, float(zone_diameter_mm))


@dataclass(frozen=True)
class ApicalPowers:
    """Principal powers (D) at the apex (∇z = 0) and the steep principal axis (degrees)."""

    steep_D: float
    flat_D: float
    steep_axis_deg: float
    x_mm: float
    y_mm: float


def apical_powers(surface: FittedSurface) -> ApicalPowers:
    """Principal curvatures at the apex: there ∇z = 0, so they are the eigenvalues of −∇²z."""
    x0, y0 = apex_mm(surface)
    zxx, zxy, zyy = (float(h) for h in surface.hessian(x0, y0))
    k, vec = np.linalg.eigh(-np.array([[zxx, zxy], [zxy, zyy]]))  # ascending: k[1] steep
    axis = np.degrees(np.arctan2(vec[1, 1], vec[0, 1])) % 180.0
    return ApicalPowers(float(keratometric_power_D(k[1])), float(keratometric_power_D(k[0])),
                        float(axis), x0, y0)


@dataclass(frozen=True)
class CornealOptics:
    """Everything a topographer's summary shows for one anterior surface."""

    surface: FittedSurface
    sim_k: SimK
    kmax: KMax
    apical: ApicalPowers

    def as_dict(self) -> dict:
        return {"sim_k": asdict(self.sim_k) | {"mean_D": self.sim_k.mean_D}, "kmax": asdict(self.kmax),
                "apical": asdict(self.apical),
                "fit": {k: v for k, v in asdict(self.surface).items() if k != "zernike_coefficients_mm"}}


def analyse_anterior(points_mm, zernike_order: int = 10, symmetry: str = "full",
                     sim_k_zone_mm: float = 3.0, kmax_zone_mm: float = 8.0,
                     kmax_kind: str = "tangential") -> CornealOptics:
    """Fit the anterior points and compute Sim-K, Kmax and the apical powers (apex-centred)."""
    surface = fit_anterior_surface(points_mm, zernike_order, symmetry)
    return CornealOptics(surface, sim_k(surface, sim_k_zone_mm), kmax(surface, kmax_kind, kmax_zone_mm),
                         apical_powers(surface))
