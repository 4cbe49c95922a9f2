"""Scenes: a TOML file validated into typed dataclasses. Unknown keys, wrong types and
out-of-range values are rejected with one line naming the key (e.g. `mesh.n_layers: ...`).

Sections: geometry, mesh, model, materials.{collagen,crosslink,matrix}, loading, solver
(with solver.newton, solver.dynamic_relaxation and solver.arc_length), output, damage, topography (workflows/reference.py). Reading a TOML file into a Scene: scene_io.py. Every key is optional; defaults are
the paper's (Table 1, Table 2) and documented in docs/scenes.md.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

from ..analysis.resolution import ResolutionChoice, choose
from ..constitutive.crosslinking import CrosslinkingParameters
from ..constitutive.damage import DamageParameters
from ..constitutive.materials import Materials
from ..errors import InputError
from ..fem.parameters import LIMBUS_KINDS, SYMMETRIC_TANGENT_LIMBUS, ModelParameters
from ..geometry.biconic import CorneaGeometry
from ..geometry.ablation import SurgeryParameters
from ..geometry.elevation_map import TopographyParameters
from ..geometry.grid import MeshParameters
from ..solvers.arc_length.options import ArcLengthOptions
from ..solvers.dynamic_relaxation.options import DynamicRelaxationOptions
from ..solvers.newton_options import NewtonOptions
from ..validation import in_range, require, require_bool, require_choice, require_integer, require_number
from .reference import check_scene, surface_symmetry
from .schema import build
from .treatment import check_treatments

SOLVER_METHODS = ("newton", "dynamic-relaxation", "arc-length")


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
        require_number(self.iop_max_mmHg, "iop_max_mmHg", f"must be in (0, 200] mmHg (got {self.iop_max_mmHg})",
                       0, 200, lo_open=True)
        require_integer(self.steps, "steps", f"must be an integer in 1..10000 (got {self.steps})", 1, 10000)
        levels = self.iop_mmHg
        require(all(in_range(v, 0, 200, lo_open=True) for v in levels), "iop_mmHg",
                "levels must be finite and in (0, 200] mmHg")
        require(all(b > a for a, b in zip(levels, levels[1:])), "iop_mmHg", "levels must be strictly increasing")
        require_choice(self.limbus, "limbus", LIMBUS_KINDS)

    def levels(self) -> list[float]:
        if self.iop_mmHg:
            return [float(v) for v in self.iop_mmHg]
        return [self.iop_max_mmHg * (k + 1) / self.steps for k in range(self.steps)]


@dataclass(frozen=True)
class SolverParameters:
    """method: 'newton' (PETSc SNES), 'dynamic-relaxation', or 'arc-length' (path-following
    from 0 to the last IOP level by arc length, through limit points: workflows/path.py; the
    levels in between are not solved, every converged point of the path is recorded).
    max_cutbacks: how many times in a row a failing load increment is halved before the run
    stops (exit status 3); max_substeps: solves allowed for one IOP level before the run stops
    (a creeping, not converging, model); predictor: start every load step (Newton and DR) from
    the linear extrapolation of the last two converged states instead of the last one
    (solvers/stepping.py, LinearPredictor). arc_length.target_load is set by the run and may
    not be given; arc_length.max_displacement is the apex displacement (mm) that ends the path."""

    method: str = "newton"
    max_cutbacks: int = 8
    max_substeps: int = 64
    predictor: bool = True
    # linear_solver "auto": the direct solver where it fits in memory, else GMRES + GAMG (memory.py)
    newton: NewtonOptions = field(default_factory=lambda: NewtonOptions(linear_solver="auto"))
    dynamic_relaxation: DynamicRelaxationOptions = field(default_factory=DynamicRelaxationOptions)
    arc_length: ArcLengthOptions = field(default_factory=ArcLengthOptions)

    def __post_init__(self):
        require_choice(self.method, "method", SOLVER_METHODS)
        if self.arc_length.target_load is not None:
            raise InputError("arc_length.target_load", "is set by the run (the last IOP level); remove it")
        require_integer(self.max_cutbacks, "max_cutbacks", f"must be an integer in 0..30 (got {self.max_cutbacks})",
                        0, 30)
        require_integer(self.max_substeps, "max_substeps",
                        f"must be an integer in 1..100000 (got {self.max_substeps})", 1, 100000)


@dataclass(frozen=True)
class OutputParameters:
    """fields: write ParaView fields (VTX displacement + damage, VTU trusses and anterior
    surface); plots: write PNGs; clinical: keratometry and pachymetry in summary.json (and
    their maps when plots are on); mirror: a reduced (half, quarter) model's solution.npz,
    fields, SI profile and clinical outputs cover the whole cornea, reflected from the part
    solved (results/mirror.py); false: the part solved only."""

    fields: bool = True
    plots: bool = True
    clinical: bool = True
    mirror: bool = True

    def __post_init__(self):
        for name in ("fields", "plots", "clinical", "mirror"):
            require_bool(getattr(self, name), name)


def _check_two_grid(mesh: MeshParameters, element: str) -> None:
    """DR's two-grid mass solves its coarse level on the grid of N_M / 2 with the same symmetry,
    which must itself be a valid grid of that part, and transfers between the grids' nodes."""
    if element == "q2":
        raise InputError("solver.dynamic_relaxation.mass", '"two-grid" transfers between the grids\' '
                         "nodes: it needs a trilinear element (model.element 'q1' or 'q1-sri'); use "
                         '"multigrid" with q2')
    n = mesh.n_meridian
    if n % 2 or n < 8 or (mesh.symmetry != "full" and (n // 2) % 2):
        need = "a multiple of 4" if mesh.symmetry != "full" else "even"
        raise InputError("mesh.n_meridian", f'solver.dynamic_relaxation.mass = "two-grid" coarsens the grid '
                         f"to N_M / 2: n_meridian must be {need} and >= 8 for the {mesh.symmetry} model "
                         f"(got {n})")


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
    crosslinking: CrosslinkingParameters = field(default_factory=CrosslinkingParameters)
    surgery: SurgeryParameters = field(default_factory=SurgeryParameters)

    def __post_init__(self):
        check_scene(self)  # topography vs geometry and symmetry (reference.py)
        check_treatments(self)  # zone sizes, the residual bed, symmetry (treatment.py)
        self.damage.require_part(self.mesh.symmetry, "damage")
        if self.mesh.resolution == "auto":
            if self.model.kind == "coupled":
                raise InputError("mesh.resolution", "'auto' is for the ecm-only and variance-based models: the "
                                 "coupled model's mesh sets its f-bar, part of its physics; allowed: 'manual'")
            self.resolution_choice  # raises InputError if no mesh meets the target
        if self.damage.progression_steps and self.solver.method == "arc-length":
            raise InputError("damage.progression_steps", "a damage progression is stepped by Newton or "
                             "dynamic relaxation; use solver.method 'newton' or 'dynamic-relaxation'")
        if self.solver.method == "dynamic-relaxation" and self.solver.dynamic_relaxation.mass == "two-grid":
            _check_two_grid(self.resolved_mesh, self.model.element)
        if self.solver.newton.linear_solver == "ldlt" and self.loading.limbus not in SYMMETRIC_TANGENT_LIMBUS:
            raise InputError("solver.newton.linear_solver", f"'ldlt' needs a symmetric tangent (limbus "
                             f"{' or '.join(SYMMETRIC_TANGENT_LIMBUS)}); use 'direct' or 'lu'")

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
        cxl = self.crosslinking  # an off-centre cross-linking zone too
        if self.damage.symmetric_about_x0 and cxl.symmetric_about_x0 and about_x0:
            return "quarter" if self.damage.symmetric_about_y0 and cxl.symmetric_about_y0 and about_y0 else "half"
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
