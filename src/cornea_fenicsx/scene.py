"""Scenes: a TOML file validated into typed dataclasses. Unknown keys, wrong types and
out-of-range values are rejected with one line naming the key (e.g. `mesh.n_layers: ...`).

Sections: geometry, mesh, model, materials.{collagen,crosslink,matrix}, loading, solver
(with solver.newton and solver.dynamic_relaxation), output, damage, topography (reference.py). Every key is optional; defaults are
the paper's (Table 1, Table 2) and documented in docs/scenes.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from .damage import DamageParameters
from .errors import InputError
from .geometry import CorneaGeometry
from .grid import MeshParameters
from .constituents import Materials
from .model import LIMBUS_KINDS, ModelParameters
from .resolution import ResolutionChoice, choose
from .reference import TopographyParameters, check_scene, resolve_paths, surface_symmetry
from .solvers.dynamic_relaxation import DynamicRelaxationOptions
from .solvers.newton import NewtonOptions

SOLVER_METHODS = ("newton", "dynamic-relaxation")


@dataclass(frozen=True)
class LoadingParameters:
    """IOP ramp (mmHg) and limbus support.

    Either `iop_mmHg` (explicit increasing levels, the output steps) or `iop_max_mmHg` with
    `steps` equal increments from 0. A level that fails is approached by cut-back sub-steps.
    """

    iop_max_mmHg: float = 30.0
    steps: int = 10
    iop_mmHg: tuple = ()
    limbus: str = "clamped"

    def __post_init__(self):
        if not math.isfinite(self.iop_max_mmHg) or not 0 < self.iop_max_mmHg <= 200:
            raise InputError("iop_max_mmHg", f"must be in (0, 200] mmHg (got {self.iop_max_mmHg})")
        if not 1 <= self.steps <= 10000:
            raise InputError("steps", f"must be an integer in 1..10000 (got {self.steps})")
        levels = self.iop_mmHg
        if any(not math.isfinite(v) or not 0 < v <= 200 for v in levels):
            raise InputError("iop_mmHg", "levels must be finite and in (0, 200] mmHg")
        if any(b <= a for a, b in zip(levels, levels[1:])):
            raise InputError("iop_mmHg", "levels must be strictly increasing")
        if self.limbus not in LIMBUS_KINDS:
            raise InputError("limbus", f"must be one of {', '.join(LIMBUS_KINDS)} (got {self.limbus!r})")

    def levels(self) -> list[float]:
        if self.iop_mmHg:
            return [float(v) for v in self.iop_mmHg]
        return [self.iop_max_mmHg * (k + 1) / self.steps for k in range(self.steps)]


@dataclass(frozen=True)
class SolverParameters:
    """method: 'newton' (PETSc SNES) or 'dynamic-relaxation'. max_cutbacks: how many times in a
    row a failing load increment is halved before the run stops (exit status 3); max_substeps:
    solves allowed for one IOP level before the run stops (a creeping, not converging, model);
    predictor: start every load step (both methods) from the linear extrapolation of the last
    two converged states instead of the last one (solvers/stepping.py, LinearPredictor)."""

    method: str = "newton"
    max_cutbacks: int = 8
    max_substeps: int = 64
    predictor: bool = True
    newton: NewtonOptions = field(default_factory=NewtonOptions)
    dynamic_relaxation: DynamicRelaxationOptions = field(default_factory=DynamicRelaxationOptions)

    def __post_init__(self):
        if self.method not in SOLVER_METHODS:
            raise InputError("method", f"must be one of {', '.join(SOLVER_METHODS)} (got {self.method!r})")
        if not 0 <= self.max_cutbacks <= 30:
            raise InputError("max_cutbacks", f"must be an integer in 0..30 (got {self.max_cutbacks})")
        if not 1 <= self.max_substeps <= 100000:
            raise InputError("max_substeps", f"must be an integer in 1..100000 (got {self.max_substeps})")


@dataclass(frozen=True)
class OutputParameters:
    """fields: write ParaView fields (VTX displacement + damage, VTU trusses and anterior
    surface); plots: write PNGs; clinical: keratometry and pachymetry in summary.json (and
    their maps when plots are on)."""

    fields: bool = True
    plots: bool = True
    clinical: bool = True


@dataclass(frozen=True)
class Scene:
    geometry: CorneaGeometry = field(default_factory=CorneaGeometry)
    mesh: MeshParameters = field(default_factory=MeshParameters)
    model: ModelParameters = field(default_factory=ModelParameters)
    materials: Materials = field(default_factory=Materials)
    loading: LoadingParameters = field(default_factory=LoadingParameters)
    solver: SolverParameters = field(default_factory=SolverParameters)
    output: OutputParameters = field(default_factory=OutputParameters)
    damage: DamageParameters = field(default_factory=DamageParameters)
    topography: TopographyParameters = field(default_factory=TopographyParameters)

    def __post_init__(self):
        check_scene(self)  # topography vs geometry and symmetry (reference.py)
        sym, dmg = self.mesh.symmetry, self.damage
        if sym in ("half", "quarter") and not dmg.symmetric_about_x0:
            raise InputError("mesh.symmetry", f"'{sym}' needs damage.centre_x_mm = 0 (the cone "
                             "must be mirror-symmetric about x = 0); use 'full'")
        if sym == "quarter" and not dmg.symmetric_about_y0:
            raise InputError("mesh.symmetry", "'quarter' needs a damage field symmetric about "
                             "y = 0 (damage.centre_y_mm = 0); use 'half' for a cone on the SI meridian")
        if self.mesh.resolution == "auto":
            if self.model.kind == "coupled":
                raise InputError("mesh.resolution", "'auto' is for the ecm-only and variance-based models: the "
                                 "coupled model's mesh sets its f-bar, part of its physics; allowed: 'manual'")
            self.resolution_choice  # raises InputError if no mesh meets the target

    @functools.cached_property  # (frozen: computed once, then read by every resolved_mesh)
    def resolution_choice(self) -> ResolutionChoice | None:
        """The mesh picked by mesh.resolution = 'auto' (None when 'manual')."""
        if self.mesh.resolution != "auto":
            return None
        return choose(self.model.kind, self.model.element, self.mesh.target_error)

    def cheapest_symmetry(self, n_meridian: int | None = None) -> str:
        """The smallest symmetric part the geometry, damage and loading allow: the biconic, the
        trusswork (even N_M), the IOP and the limbus are mirror-symmetric about x = 0 and
        y = 0; a damage field may break either plane."""
        if (n_meridian or self.mesh.n_meridian) % 2:
            return "full"
        about_x0, about_y0 = surface_symmetry(self)  # an elevation map may break either plane
        if self.damage.symmetric_about_x0 and about_x0:
            return "quarter" if self.damage.symmetric_about_y0 and about_y0 else "half"
        return "full"

    @property
    def resolved_mesh(self) -> MeshParameters:
        """The mesh parameters with 'auto' resolution replaced by the chosen N_M, N_L and 'auto'
        symmetry by the cheapest valid one."""
        mesh, choice = self.mesh, self.resolution_choice
        if choice is not None:  # (target_error back to its default: one cache file per mesh)
            mesh = dataclasses.replace(mesh, n_meridian=choice.n_meridian, n_layers=choice.n_layers,
                                       resolution="manual", target_error=MeshParameters.target_error)
        if mesh.symmetry == "auto":
            mesh = dataclasses.replace(mesh, symmetry=self.cheapest_symmetry(mesh.n_meridian))
        return mesh

    def describe_mesh(self) -> str:
        """One line on the mesh solved, saying what 'auto' chose and why."""
        mesh, choice = self.resolved_mesh, self.resolution_choice
        text = f"N_M={mesh.n_meridian}, N_L={mesh.n_layers}"
        if choice is not None:
            text += (f" (resolution auto: predicted apex error {100 * choice.predicted_error:.2g} % <= "
                     f"{100 * choice.target_error:.2g} %{', extrapolated' if choice.extrapolated else ''})")
        if self.mesh.symmetry == "auto":
            return text + f", symmetry auto -> {mesh.symmetry}"
        return text + f", symmetry {mesh.symmetry}"

    def with_values(self, values: dict) -> "Scene":
        """A copy with dotted keys replaced, e.g. {'materials.collagen.k1_MPa': 2.0}, validated."""
        table = self.to_dict()
        for key, value in values.items():
            node = table
            *path, last = key.split(".")
            for k in path:
                node = node[k]
            if last not in node:
                raise InputError(key, "is not a scene key")
            node[last] = value
        return build(Scene, table)

    def to_dict(self) -> dict:
        return _to_plain(dataclasses.asdict(self))


def _to_plain(obj):
    if isinstance(obj, dict):
        return {k: _to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_plain(v) for v in obj]
    return obj


# -- validation -------------------------------------------------------------------------------
def _type_name(tp) -> str:
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false",
            tuple: "an array of numbers", dict: "a table"}.get(tp, getattr(tp, "__name__", str(tp)))


def _check_value(value, tp, key):
    """Type-check one TOML value against a dataclass field type (no silent coercion)."""
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(key, f"must be a number (got {value!r})")
        if not math.isfinite(value):
            raise InputError(key, f"must be finite (got {value!r})")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(key, f"must be an integer (got {value!r})")
        return value
    if tp is bool or tp is str:
        if not isinstance(value, tp):
            raise InputError(key, f"must be {_type_name(tp)} (got {value!r})")
        return value
    if tp is tuple:
        if not isinstance(value, list):
            raise InputError(key, f"must be an array of numbers (got {value!r})")
        return tuple(_check_value(v, float, key) for v in value)
    if tp is dict:
        if not isinstance(value, dict):
            raise InputError(key, f"must be a table (got {value!r})")
        return dict(value)
    raise TypeError(f"unsupported field type {tp} for {key}")


def build(cls, table, prefix: str = ""):
    """Validate a (nested) TOML table into dataclass `cls`, naming keys by their dotted path."""
    if not isinstance(table, dict):
        raise InputError(prefix.rstrip(".") or "scene", "must be a table")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in table:
        if key not in names:
            raise InputError(prefix + key, f"unknown key; allowed: {', '.join(sorted(names))}")
    kwargs = {}
    for name, value in table.items():
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = build(tp, value, f"{prefix}{name}.")
        else:
            kwargs[name] = _check_value(value, tp, prefix + name)
    try:
        return cls(**kwargs)
    except InputError as err:
        raise err.prefixed(prefix) from None


def parse_override(text: str) -> tuple[list[str], object]:
    """'section.key=value' -> (['section', 'key'], value); value parsed as TOML, else a string."""
    if "=" not in text:
        raise InputError("--set", f"expects section.key=value (got {text!r})")
    path, raw = text.split("=", 1)
    keys = path.strip().split(".")
    if not all(keys):
        raise InputError("--set", f"expects section.key=value (got {text!r})")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return keys, value


def apply_overrides(table: dict, overrides: list[str]) -> dict:
    for text in overrides:
        keys, value = parse_override(text)
        node = table
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise InputError(".".join(keys), "overrides a value that is not a table")
        node[keys[-1]] = value
    return table


def read_table(path: Path) -> dict:
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(str(path), "no such scene file") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(str(path), f"is not valid TOML ({err})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(str(path), f"cannot be read ({err})") from None


def load_scene(path: Path, overrides: list[str] = ()) -> Scene:
    """Read, override and validate a scene file. Relative file paths (reference.PATH_KEYS) are
    relative to the scene file's directory, those given by --set to the current directory."""
    table = resolve_paths(read_table(path), Path(path).absolute().parent)
    table = resolve_paths(apply_overrides(table, list(overrides)), Path.cwd())
    _check_resolution_keys(table.get("mesh"))
    return build(Scene, table)


def _check_resolution_keys(mesh) -> None:
    """With resolution = 'auto' the mesh size is chosen, so giving it as well is a contradiction."""
    if isinstance(mesh, dict) and mesh.get("resolution") == "auto":
        for key in ("n_meridian", "n_layers"):
            if key in mesh:
                raise InputError(f"mesh.{key}", "must not be given with mesh.resolution = 'auto' "
                                 "(the resolution chooses it); remove it or set resolution = 'manual'")


def scene_to_toml(scene: Scene) -> str:
    """The scene as TOML (every key explicit), for reproducing a run from its output alone."""
    lines: list[str] = []

    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, float):
            return repr(v)
        return str(v)

    def emit(table, path):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) or k == "petsc_options"}
        subs = {k: v for k, v in table.items() if k not in scalars}
        if path:
            lines.append(f"\n[{'.'.join(path)}]")
        for k, v in scalars.items():
            if isinstance(v, dict):
                inner = ", ".join(f'"{kk}" = {fmt(vv)}' for kk, vv in v.items())
                lines.append(f"{k} = {{{inner}}}")
            else:
                lines.append(f"{k} = {fmt(v)}")
        for k, v in subs.items():
            emit(v, path + [k])

    table = scene.to_dict()
    if scene.mesh.resolution == "auto":  # chosen, not given (load_scene refuses both)
        for key in ("n_meridian", "n_layers"):
            table["mesh"].pop(key)
    emit(table, [])
    return "\n".join(lines).lstrip() + "\n"
