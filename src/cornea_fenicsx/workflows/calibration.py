"""`cornea calibrate`: least-squares fit of material parameters to an IOP-apex curve.

The model is built once on the cheapest symmetric part of the scene (same answer, tested) and
re-solved for each parameter set with `CorneaModel.set_materials` (no recompilation). The fit
runs in log-parameters (all fitted parameters are positive moduli or rates), by
scipy.optimize.least_squares with finite-difference Jacobians; residuals are
(apex_model - apex_data) / sd when the CSV gives sd_mm, else unweighted. Confidence intervals
come from the Jacobian at the optimum: cov = s^2 (J^T J)^-1 with s^2 = 1 (weighted by sd) or
the residual variance SSR / (m - n) (unweighted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, SolverFailure
from ..inputs import read_rows
from .factories import build_model, make_solver
from .scene import Scene

ALIASES = {
    "coupled": {"k1": "materials.collagen.k1_MPa", "k2": "materials.collagen.k2",
                "epsilon": "materials.crosslink.epsilon_MPa"},
    "variance-based": {"k1": "materials.vb_fibres.k1_MPa", "k2": "materials.vb_fibres.k2"},
    "ecm-only": {},
}
COMMON = {"mu1": "materials.matrix.mu1_MPa", "bulk": "materials.matrix.bulk_MPa"}


@dataclass(frozen=True)
class CurveData:
    iop_mmHg: np.ndarray
    apex_mm: np.ndarray
    sd_mm: np.ndarray | None


def read_curve_csv(path: Path) -> CurveData:
    """Columns iop_mmHg, apex_mm[, sd_mm]; IOP strictly increasing and > 0; sd > 0."""
    path = Path(path)
    rows = read_rows(path, "--data")
    if not rows:
        raise InputError("--data", f"{path} is empty; expected columns iop_mmHg, apex_mm[, sd_mm]")
    header = [c.strip() for c in rows[0]]
    if header[:2] != ["iop_mmHg", "apex_mm"] or header[2:] not in ([], ["sd_mm"]):
        raise InputError("--data", f"header must be 'iop_mmHg,apex_mm[,sd_mm]' (got {','.join(header)})")
    values = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputError(f"--data line {n}", f"expected {len(header)} columns (got {len(row)})")
        try:
            vals = [float(c) for c in row]
        except ValueError:
            raise InputError(f"--data line {n}", f"values must be numbers (got {','.join(row)})") from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"--data line {n}", "values must be finite")
        values.append(vals)
    if not values:
        raise InputError("--data", "no data rows")
    a = np.array(values)
    iop, apex = a[:, 0], a[:, 1]
    if np.any(iop <= 0) or np.any(np.diff(iop) <= 0):
        raise InputError("--data iop_mmHg", "must be > 0 and strictly increasing")
    sd = a[:, 2] if a.shape[1] == 3 else None
    if sd is not None and np.any(sd <= 0):
        raise InputError("--data sd_mm", "must be > 0")
    return CurveData(iop, apex, sd)


def resolve_names(scene: Scene, names: list[str]) -> list[str]:
    """Short names (k1, k2, epsilon, mu1, bulk) or dotted scene keys -> dotted scene keys."""
    aliases = {**ALIASES[scene.model.kind], **COMMON}
    keys = []
    table = scene.to_dict()
    for name in names:
        key = aliases.get(name, name)
        node = table
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise InputError("--fit", f"unknown parameter {name!r}; use one of "
                                 f"{', '.join(aliases)} or a dotted scene key")
            node = node[part]
        if not isinstance(node, float) or node <= 0:
            raise InputError("--fit", f"{name!r} must be a positive number in the scene (got {node!r})")
        keys.append(key)
    if len(set(keys)) != len(keys):
        raise InputError("--fit", "a parameter is named twice")
    return keys


def _get(scene: Scene, key: str) -> float:
    node = scene.to_dict()
    for part in key.split("."):
        node = node[part]
    return float(node)


class CurveModel:
    """Apex displacement at given IOP levels as a function of scene parameters."""

    def __init__(self, scene: Scene, levels, comm):
        self.scene = scene.with_values({"mesh.symmetry": scene.cheapest_symmetry()})
        self.model = build_model(self.scene, comm)
        self.solver = make_solver(self.scene, self.model)
        self.levels = [float(v) for v in levels]
        self.evaluations = 0

    def close(self) -> None:
        self.solver.close()
        self.model.close()

    def apex(self, values: dict) -> np.ndarray:
        from ..solvers.stepping import LoadSteppingFailure, ramp

        scene = self.scene.with_values(values)
        self.model.set_materials(scene.materials)
        self.model.u.x.array[:] = 0.0
        self.evaluations += 1
        out = []
        try:
            ramp(self.levels, self.model.set_iop_mmHg, self.solver, scene.solver.max_cutbacks,
                 on_level=lambda rec: out.append(self.model.apex_displacement_mm()),
                 max_substeps=scene.solver.max_substeps)
        except LoadSteppingFailure as err:
            raise SolverFailure(f"model failed at parameters {values}: {err}") from None
        return np.array(out)


@dataclass
class CalibrationResult:
    keys: list
    initial: dict
    fitted: dict
    std: dict
    ci95: dict
    residuals: np.ndarray
    model_apex: np.ndarray
    cost: float
    evaluations: int
    message: str

    def as_dict(self) -> dict:
        return {"parameters": self.keys, "initial": self.initial, "fitted": self.fitted,
                "std": self.std, "ci95": self.ci95, "residuals": self.residuals.tolist(),
                "model_apex_mm": self.model_apex.tolist(), "cost": self.cost,
                "evaluations": self.evaluations, "message": self.message}


def calibrate(scene: Scene, data: CurveData, names: list[str], comm, max_evaluations: int = 200) -> CalibrationResult:
    from scipy.optimize import least_squares

    keys = resolve_names(scene, names)
    x0 = np.log([_get(scene, k) for k in keys])
    curve = CurveModel(scene, data.iop_mmHg, comm)
    weights = 1.0 if data.sd_mm is None else 1.0 / data.sd_mm

    def residuals(logp):
        return (curve.apex(dict(zip(keys, np.exp(logp).tolist()))) - data.apex_mm) * weights

    try:
        fit = least_squares(residuals, x0, method="trf", diff_step=1e-4, x_scale="jac",
                            max_nfev=max_evaluations, xtol=1e-10, ftol=1e-12, gtol=1e-12)
    finally:
        curve.close()
    m, n = len(data.apex_mm), len(keys)
    J = fit.jac
    s2 = 1.0 if data.sd_mm is not None else float(fit.fun @ fit.fun) / max(m - n, 1)
    try:
        cov_log = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov_log = np.full((n, n), np.inf)
    p = np.exp(fit.x)
    std = p * np.sqrt(np.maximum(np.diag(cov_log), 0.0))  # delta method from log p to p
    model_apex = fit.fun / weights + data.apex_mm
    return CalibrationResult(
        keys, dict(zip(keys, np.exp(x0).tolist())), dict(zip(keys, p.tolist())),
        dict(zip(keys, std.tolist())),
        {k: [float(v - 1.96 * s), float(v + 1.96 * s)] for k, v, s in zip(keys, p, std)},
        fit.fun / weights, model_apex, float(fit.cost), curve.evaluations, fit.message)
