"""`mesh.resolution = "auto"`: the cheapest mesh whose predicted apex-displacement error meets
`mesh.target_error`, from the discretisation-error model measured by
benchmarks/error_model.py (analysis/error_model.json).

Per model kind and element, and per IOP level (15 and 30 mmHg) the apex displacement of the
Table 1 cornea was fitted by u(N_M, N_L) = u* + A N_M^-p + B N_L^-q. The bound used here,
(|A| N_M^-p + |B| N_L^-q) / |u*| plus the fit's largest relative residual, at the worse
level, does not let the two terms cancel, so a lucky mesh is never chosen; only meshes at
least as fine as the coarsest fitted one are candidates. The cost of a mesh is its number of nodes (q2: of its quadratic
nodes); the symmetry divides every candidate's cost alike, so it does not change the choice.

Only models that converge under refinement have an error model: the coupled model's f-bar
is part of its physics (docs/accuracy.md), so its mesh is the user's choice.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

DATA = Path(__file__).parent / "error_model.json"
MAX_N_MERIDIAN, MAX_N_LAYERS = 256, 15


@dataclass(frozen=True)
class LevelErrorModel:
    """u = u* + A N_M^-p + B N_L^-q at one IOP level (mm), fitted to within
    fit_max_relative_residual."""

    u_star_mm: float
    A_mm: float
    p: float
    B_mm: float
    q: float
    fit_max_relative_residual: float

    def relative_error(self, n_meridian, n_layers):
        """Upper bound of |u - u*| / |u*| (numpy broadcasting over the arguments)."""
        n_m, n_l = np.asarray(n_meridian, float), np.asarray(n_layers, float)
        terms = abs(self.A_mm) * n_m**-self.p + abs(self.B_mm) * n_l**-self.q
        return terms / abs(self.u_star_mm) + self.fit_max_relative_residual


@dataclass(frozen=True)
class ResolutionChoice:
    n_meridian: int
    n_layers: int
    predicted_error: float  # relative apex-displacement error (bound), worse of 15 and 30 mmHg
    target_error: float
    measured_range: tuple   # ((N_M min, max), (N_L min, max)) of the meshes behind the model

    @property
    def extrapolated(self) -> bool:
        (m0, m1), (l0, l1) = self.measured_range
        return not (m0 <= self.n_meridian <= m1 and l0 <= self.n_layers <= l1)

    def report(self) -> dict:
        return {"requested": "auto", "target_error": self.target_error,
                "predicted_error": float(self.predicted_error), "n_meridian": self.n_meridian,
                "n_layers": self.n_layers, "extrapolated": self.extrapolated,
                "error_model": "cornea_fenicsx/analysis/error_model.json"}


@functools.cache
def error_models() -> dict:
    """{(kind, element): (levels, measured_range)} from analysis/error_model.json."""
    doc = json.loads(DATA.read_text())
    models = {}
    for name, fam in doc["families"].items():
        kind, element = name.split("/")
        keys = ("u_star_mm", "A_mm", "p", "B_mm", "q", "fit_max_relative_residual")
        levels = tuple(LevelErrorModel(**{k: v[k] for k in keys}) for v in fam["levels_mmHg"].values())
        models[kind, element] = (levels, (tuple(fam["n_meridian_range"]), tuple(fam["n_layers_range"])))
    return models


def node_count(n_meridian, n_layers, element: str):
    order = 2 if element == "q2" else 1
    return (order * n_meridian + 1) ** 2 * (order * n_layers + 1)


def choose(kind: str, element: str, target_error: float) -> ResolutionChoice:
    """The cheapest (N_M, N_L) whose predicted error is <= target_error."""
    models = error_models()
    if (kind, element) not in models:
        have = ", ".join(f"{k}/{e}" for k, e in sorted(models))
        raise InputError("mesh.resolution", f"'auto' has no error model for model.kind = '{kind}' with "
                         f"model.element = '{element}' (measured: {have}); give mesh.n_meridian and n_layers")
    levels, measured = models[kind, element]
    (m_min, _), (l_min, _) = measured
    n_m, n_l = np.meshgrid(np.arange(m_min + m_min % 2, MAX_N_MERIDIAN + 1, 2),  # even: any symmetry
                           np.arange(l_min + 1 - l_min % 2, MAX_N_LAYERS + 1, 2), indexing="ij")  # odd
    error = np.max([lv.relative_error(n_m, n_l) for lv in levels], axis=0)
    cost = np.where(error <= target_error, node_count(n_m, n_l, element), np.inf)
    if not np.isfinite(cost).any():
        raise InputError("mesh.target_error", f"{target_error:g} is below what {kind}/{element} reaches up to "
                         f"N_M = {MAX_N_MERIDIAN}, N_L = {MAX_N_LAYERS} "
                         f"(predicted {error.min():.2g}); allowed: a larger target_error or another element")
    best = np.unravel_index(np.argmin(cost), cost.shape)
    return ResolutionChoice(int(n_m[best]), int(n_l[best]), float(error[best]), target_error, measured)
