"""The UFL forms of the cornea's continuum: ECM (and VB fibres), IOP follower load and the
roller limbus penalty, compiled once per model.

Residual sign: R(u) = internal - external, so the IOP enters as + p J F^-T N . v ds(posterior),
N the outward reference normal (the nominal traction is t = -p J F^-T N). The trusses are not
forms: `truss_assembly.py` adds them to the assembled vector and matrix.
"""

from __future__ import annotations

import dataclasses

import dolfinx
import ufl

from ..constitutive.crosslinking import CrosslinkingParameters
from ..constitutive.damage import DamageParameters
from ..constitutive.materials import Materials
from . import ecm
from .crosslinking import CrosslinkingForms
from .fibres import dg0_fields, strain_energy as fibre_strain_energy
from .mesh import FACET_TAGS
from .parameters import ModelParameters

# The Mooney-Rivlin tangent kernel is long; -O3 -march=native makes it faster than dolfinx's
# default -O2 (the JIT cache is per machine, so native code is safe), and letting the compiler
# reassociate (-ffast-math) more so (docs/performance.md). -fno-finite-math-only keeps NaN/Inf
# semantics: a collapsed element (J <= 0) must still give a NaN residual that the solvers
# detect, not whatever the optimiser assumed.
# timeout: how long a process waits for another compiling the same kernel (FFCx's default,
# 10 s, is shorter than a VB kernel's compile, 80-135 s: two test workers or runs starting on
# a cold cache would fail); not part of the kernels' cache key
JIT_OPTIONS = {"cffi_extra_compile_args": ["-O3", "-march=native", "-g0", "-ffast-math", "-fno-finite-math-only"],
               "timeout": 900}
# roller: penalty kappa = ROLLER_PENALTY * K / h on the limbus normal displacement (h the
# adjacent cell's diameter): on the sphere the penalty error in the apex displacement is
# ~0.1 / ROLLER_PENALTY (1e-4 here), well below the discretisation error
ROLLER_PENALTY = 1.0e3


def symbolic_parameters(material, msh):
    """A copy of a frozen parameter dataclass whose float fields are dolfinx Constants, so the
    compiled forms do not depend on the values: changing a material (calibration, damage
    studies) updates the Constants instead of JIT-compiling new kernels."""
    constants = {f.name: dolfinx.fem.Constant(msh, float(getattr(material, f.name)))
                 for f in dataclasses.fields(material)
                 if isinstance(getattr(material, f.name), float)}
    symbolic = object.__new__(type(material))  # bypasses validation: the floats were validated
    for f in dataclasses.fields(material):
        object.__setattr__(symbolic, f.name, constants.get(f.name, getattr(material, f.name)))
    return symbolic, constants


def damage_ufl(damage: DamageParameters, X, severity=1.0):
    """d as a UFL expression of the reference coordinates X (evaluated at quadrature points),
    times `severity` (a Constant in the model's forms: the damage grows in place, without
    recompiling, in a damage progression)."""
    rho2 = (X[0] - damage.centre_x_mm) ** 2 + (X[1] - damage.centre_y_mm) ** 2
    return severity * damage.d_max * ufl.max_value(0.0, 1.0 - rho2 / damage.radius_mm**2)


def damage_field(cornea_mesh, degree: int, damage: DamageParameters):
    """d as a scalar Lagrange Function of `degree` on the mesh (for output; zero when healthy)."""
    space = dolfinx.fem.functionspace(cornea_mesh.mesh, ("Lagrange", degree))
    d = dolfinx.fem.Function(space, name="damage")
    if damage.active:
        X = ufl.SpatialCoordinate(cornea_mesh.mesh)
        d.interpolate(dolfinx.fem.Expression(damage_ufl(damage, X), space.element.interpolation_points))
    return d


class CorneaForms:
    """The compiled forms of one model: `residual` (L), `jacobian` (a), `pressure_load` (the
    IOP term alone, for ||F_ext||) and `energy` (the continuum's strain energy).

    u: the displacement Function; pressure: the IOP Constant (MPa). Material values live in
    dolfinx Constants (`set_materials`), so a new material needs no recompilation."""

    def __init__(self, cornea_mesh, u, pressure, materials: Materials, params: ModelParameters,
                 damage: DamageParameters, limbus: str,
                 crosslinking: CrosslinkingParameters = CrosslinkingParameters()):
        msh = cornea_mesh.mesh
        self.cmesh, self.u, self.params = cornea_mesh, u, params
        V = u.function_space
        self.matrix, self._matrix_constants = symbolic_parameters(materials.matrix, msh)
        self._fibre_constants = {}
        self.fibre_fields = None  # the VB model's DG0 directions and dispersion (kind 'variance-based')
        v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
        F = ufl.Identity(3) + ufl.grad(u)
        dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": params.solid_quadrature})
        # selective reduced integration: the volumetric term at one point per cell
        dx_vol = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": 0}) if params.element == "q1-sri" else dx
        ds = ufl.Measure("ds", domain=msh, subdomain_data=cornea_mesh.facet_tags,
                         metadata={"quadrature_degree": params.solid_quadrature})
        # the damage's severity (1: the scene's field; CorneaModel.set_damage_severity)
        self.damage_severity = dolfinx.fem.Constant(msh, 1.0)
        scale = 1.0
        if damage.active:  # its numbers as Constants too: a new cone compiles no new kernels
            symbolic_damage, self._damage_constants = symbolic_parameters(damage, msh)
            scale = 1.0 - damage_ufl(symbolic_damage, ufl.SpatialCoordinate(msh), self.damage_severity)
        fibre_scale, scale = self._treated(cornea_mesh, crosslinking, scale)
        fibres = self._fibre_energy(F, materials, fibre_scale, dx) if params.kind == "variance-based" else None
        energy = (ecm.isochoric_energy(self.matrix, F, scale) * dx
                  + ecm.volumetric_energy(self.matrix, ufl.det(F)) * dx_vol)
        # the ECM by its closed-form stress (half the kernel of ufl.derivative: the residual is
        # what dynamic relaxation evaluates every iteration), the VB fibres by ufl.derivative
        residual = (ufl.inner(ecm.isochoric_stress(self.matrix, F, scale), ufl.grad(v)) * dx
                    + ufl.inner(ecm.volumetric_stress(self.matrix, F), ufl.grad(v)) * dx_vol)
        if fibres is not None:
            energy += fibres
            residual += ufl.derivative(fibres, u, v)
        N = ufl.FacetNormal(msh)
        pressure_form = pressure * ufl.det(F) * ufl.inner(ufl.inv(F).T * N, v) * ds(FACET_TAGS["posterior"])
        residual += pressure_form
        # -dR/dp (the residual is linear in p), compiled at first use: only arc length needs it
        self._unit_load_ufl = -ufl.det(F) * ufl.inner(ufl.inv(F).T * N, v) * ds(FACET_TAGS["posterior"])
        self._unit_load = None
        if limbus == "roller":  # penalty kappa (u.nu)(v.nu) on the limbus face
            kappa = ROLLER_PENALTY * materials.matrix.bulk_MPa / ufl.CellDiameter(msh)
            ds_limbus = ufl.Measure("ds", domain=msh, subdomain_data=cornea_mesh.facet_tags,
                                    metadata={"quadrature_degree": 2})(FACET_TAGS["limbus"])
            residual += kappa * ufl.dot(u, N) * ufl.dot(v, N) * ds_limbus
        compile_form = lambda f: dolfinx.fem.form(f, jit_options=JIT_OPTIONS)  # noqa: E731
        self.residual = compile_form(residual)
        self.jacobian_ufl = ufl.derivative(residual, u, du)  # (matrix_free.py: its action)
        self.jacobian = compile_form(self.jacobian_ufl)
        self.pressure_load = compile_form(pressure_form)
        self.energy = compile_form(energy)

    def _treated(self, cornea_mesh, crosslinking: CrosslinkingParameters, scale):
        """(VB fibre scale, ECM scale) with cross-linking: the damage factor times the k1 factor,
        and times the μ1 and μ2 factors (a pair); both `scale` when untreated."""
        self.crosslinking = None
        if not crosslinking.active:
            return scale, scale
        self.crosslinking = cxl = CrosslinkingForms(cornea_mesh, crosslinking)
        return scale * cxl.factor("k1"), (scale * cxl.factor("mu1"), scale * cxl.factor("mu2"))

    @property
    def load_per_unit_pressure(self):
        """The compiled form of f = -dR/dp = -J F^-T N . v ds(posterior): the IOP's nominal
        force per MPa at the current u (a follower load), the arc-length solver's load vector.
        Compiled at the first use (collective), so the models that never need it pay nothing."""
        if self._unit_load is None:
            self._unit_load = dolfinx.fem.form(self._unit_load_ufl, jit_options=JIT_OPTIONS)
        return self._unit_load

    def _fibre_energy(self, F, materials: Materials, scale, dx):
        """The VB fibres' energy form, on DG0 fields of the cells' mean directions and dispersion."""
        self.fibre_fields = f = dg0_fields(self.cmesh, materials.dispersion)
        fibres, self._fibre_constants = symbolic_parameters(materials.vb_fibres, self.cmesh.mesh)
        return fibre_strain_energy(fibres, F, [f["a1"], f["a2"]], f["kappa"], f["mean_cos4"], scale=scale) * dx

    def set_materials(self, materials: Materials) -> None:
        """New matrix and VB fibre values into the Constants (the dispersion profile is fixed)."""
        for name, const in self._matrix_constants.items():
            const.value = getattr(materials.matrix, name)
        for name, const in self._fibre_constants.items():
            const.value = getattr(materials.vb_fibres, name)
