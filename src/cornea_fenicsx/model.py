"""The coupled multiscale cornea model: residual and Jacobian of ECM (UFL) + IOP follower load
+ trusswork (custom assembly), with limbus and symmetry conditions. Solver-agnostic: Newton and
dynamic relaxation both call `residual` and `jacobian`.

Residual sign: R(u) = internal - external, so the IOP enters as + p J F^-T N . v ds(posterior),
N the outward reference normal (the nominal traction is t = -p J F^-T N).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .damage import DamageParameters
from .constituents import Materials
from .mesh import FACET_TAGS, CorneaMesh
from .microstructure import build_trusswork
from .truss_assembly import TrussAssembler

MMHG_TO_MPA = 1.33322e-4
# The Mooney-Rivlin tangent kernel is long; -O3 -march=native makes it ~25 % faster than
# dolfinx's default -O2 (the JIT cache is per machine, so native code is safe), and letting
# the compiler reassociate (-ffast-math) another 1.7x (ECM tangent at N_M = 26: 47 -> 28 ms).
# -fno-finite-math-only keeps NaN/Inf semantics: a collapsed element (J <= 0) must still give
# a NaN residual that the solvers detect, not whatever the optimiser assumed.
JIT_OPTIONS = {"cffi_extra_compile_args": ["-O3", "-march=native", "-g0", "-ffast-math", "-fno-finite-math-only"]}
CFL_3D_SAFETY = 1.5
MODEL_KINDS = ("coupled", "ecm-only", "variance-based")
LIMBUS_KINDS = ("clamped", "pinned", "roller")
# roller: penalty kappa = ROLLER_PENALTY * K / h on the limbus normal displacement (h the
# adjacent cell's diameter): on the sphere the penalty error in the apex displacement is
# ~0.1 / ROLLER_PENALTY (1e-4 here), well below the discretisation error
ROLLER_PENALTY = 1.0e3
ELEMENTS = ("q1", "q1-sri", "q2")


@dataclass(frozen=True)
class ModelParameters:
    """Which model and how the solid is discretised.

    kind: 'coupled' (the paper's CM: ECM + trusses), 'variance-based' (VB: ECM + two dispersed
    fibril families, paper App. B) or 'ecm-only' (verification).
    element: 'q1' (trilinear, the paper's), 'q1-sri' (trilinear with the volumetric energy
    under-integrated at the cell centre: selective reduced integration against volumetric
    locking, K/mu ~ 5e4 here) or 'q2' (triquadratic; continuum models only).
    quadrature_degree: 2 gives the paper's 2x2x2 Gauss rule on hexahedra (set explicitly:
    dolfinx's estimate for this energy is far higher); 'q2' uses at least 4 (3x3x3).
    """

    kind: str = "coupled"
    element: str = "q1"
    quadrature_degree: int = 2

    def __post_init__(self):
        if self.kind not in MODEL_KINDS:
            raise InputError("kind", f"must be one of {', '.join(MODEL_KINDS)} (got {self.kind!r})")
        if self.element not in ELEMENTS:
            raise InputError("element", f"must be one of {', '.join(ELEMENTS)} (got {self.element!r})")
        if (not isinstance(self.quadrature_degree, int) or isinstance(self.quadrature_degree, bool)
                or not 1 <= self.quadrature_degree <= 8):
            raise InputError("quadrature_degree", f"must be an integer 1..8 (got {self.quadrature_degree!r})")

        if self.element == "q2" and self.kind == "coupled":
            # trusses would join only the vertex dofs; the edge/face dofs hang on the ECM alone,
            # which is far too soft (mu ~ 1e-4 MPa) to carry the IOP: the step never converges
            raise InputError("element", "'q2' is for the continuum models (kind 'ecm-only'); "
                             "the coupled model needs 'q1' or 'q1-sri'")

    @property
    def degree(self) -> int:
        return 2 if self.element == "q2" else 1

    @property
    def solid_quadrature(self) -> int:
        return max(self.quadrature_degree, 4) if self.element == "q2" else self.quadrature_degree


def symbolic_parameters(material, msh):
    """A copy of a frozen parameter dataclass whose float fields are dolfinx Constants, so the
    compiled forms do not depend on the values: changing a material (calibration, damage
    studies) updates the Constants instead of JIT-compiling new kernels."""
    import dolfinx

    constants = {f.name: dolfinx.fem.Constant(msh, float(getattr(material, f.name)))
                 for f in dataclasses.fields(material)
                 if isinstance(getattr(material, f.name), float)}
    symbolic = object.__new__(type(material))  # bypasses validation: the floats were validated
    for f in dataclasses.fields(material):
        object.__setattr__(symbolic, f.name, constants.get(f.name, getattr(material, f.name)))
    return symbolic, constants


class CorneaModel:
    """Forms, boundary conditions and truss assembly on one cornea mesh."""

    def __init__(self, cornea_mesh: CorneaMesh, materials: Materials = Materials(),
                 params: ModelParameters = ModelParameters(), limbus: str = "clamped",
                 damage: DamageParameters = DamageParameters()):
        """limbus: 'clamped' (every limbus node fixed, the ex vivo protocol) or 'pinned' (only
        the posterior limbus ring fixed: the section rotates freely, no bending moment) or
        'roller' (u.nu = 0 on the limbus face, nu its normal, by a penalty: the face slides in its
        own plane; with radial node columns on a sphere the cap is a sector of the full shell,
        the analytic verification of docs/accuracy.md).
        damage: the keratoconus field scaling k1, epsilon, mu1, mu2 (never K)."""
        import dolfinx
        import dolfinx.fem.petsc  # noqa: F401

        if limbus not in LIMBUS_KINDS:
            raise InputError("limbus", f"must be one of {', '.join(LIMBUS_KINDS)} (got {limbus!r})")
        self.cmesh, self.materials, self.params, self.limbus = cornea_mesh, materials, params, limbus
        self.damage = damage
        msh = cornea_mesh.mesh
        self.V = dolfinx.fem.functionspace(msh, ("Lagrange", params.degree, (3,)))
        self.u = dolfinx.fem.Function(self.V, name="displacement")
        self.pressure = dolfinx.fem.Constant(msh, 0.0)  # MPa
        self._compile_forms()
        self.bcs = self._boundary_conditions()
        self.bc_dofs = np.concatenate([bc.dof_indices()[0] for bc in self.bcs]).astype(np.int64)
        self.trusswork = build_trusswork(cornea_mesh.grid)
        self.trusses = None
        if params.kind == "coupled":
            mid = self.trusswork.midpoints(cornea_mesh.grid.nodes)
            scale = 1.0 - damage.at(mid[:, 0], mid[:, 1])
            self.trusses = TrussAssembler(cornea_mesh, self.V, self.trusswork, materials, area_scale=scale)

    def _solid_energy(self, F, dx, dx_vol):
        """Strain energy of the continuum: ECM, plus the VB fibres for kind 'variance-based'
        (damage scales mu1, mu2 and the VB k1, never K)."""
        import ufl

        X = ufl.SpatialCoordinate(self.cmesh.mesh)
        scale = 1.0 - self.damage.ufl(X) if self.damage.active else 1.0
        matrix, self._matrix_constants = symbolic_parameters(self.materials.matrix, self.cmesh.mesh)
        energy = (matrix.isochoric_energy(F, scale) * dx
                  + matrix.volumetric_energy(ufl.det(F)) * dx_vol)
        extra = None
        if self.params.kind == "variance-based":
            from .fibre_field import dg0_fields

            self.fibre_fields = f = dg0_fields(self.cmesh, self.materials.dispersion)
            fibres, self._fibre_constants = symbolic_parameters(self.materials.vb_fibres, self.cmesh.mesh)
            extra = fibres.strain_energy(
                F, [f["a1"], f["a2"]], f["kappa"], f["mean_cos4"], scale=scale) * dx
            energy += extra
        self._solid_parts = (matrix, scale, extra)
        return energy

    def _solid_residual(self, F, v, dx, dx_vol):
        """The derivative of `_solid_energy` along v: the ECM by its closed-form first
        Piola-Kirchhoff stress (half the kernel of ufl.derivative, and the residual is what dynamic
        relaxation evaluates every iteration), the VB fibres by ufl.derivative."""
        import ufl

        matrix, scale, extra = self._solid_parts
        residual = (ufl.inner(matrix.isochoric_stress(F, scale), ufl.grad(v)) * dx
                    + ufl.inner(matrix.volumetric_stress(F), ufl.grad(v)) * dx_vol)
        if extra is not None:
            residual += ufl.derivative(extra, self.u, v)
        return residual

    def _compile_forms(self):
        import dolfinx
        import ufl

        msh, p = self.cmesh.mesh, self.params
        v, du = ufl.TestFunction(self.V), ufl.TrialFunction(self.V)
        F = ufl.Identity(3) + ufl.grad(self.u)
        dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": p.solid_quadrature})
        # selective reduced integration: the volumetric term at one point per cell
        dx_vol = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": 0}) if p.element == "q1-sri" else dx
        ds = ufl.Measure("ds", domain=msh, subdomain_data=self.cmesh.facet_tags,
                         metadata={"quadrature_degree": p.solid_quadrature})
        energy = self._solid_energy(F, dx, dx_vol)
        N = ufl.FacetNormal(msh)
        J = ufl.det(F)
        self._pressure_form = self.pressure * J * ufl.inner(ufl.inv(F).T * N, v) * ds(FACET_TAGS["posterior"])
        residual = self._solid_residual(F, v, dx, dx_vol) + self._pressure_form
        if self.limbus == "roller":  # penalty kappa (u.nu)(v.nu) on the limbus face
            kappa = ROLLER_PENALTY * self.materials.matrix.bulk_MPa / ufl.CellDiameter(msh)
            ds_limbus = ufl.Measure("ds", domain=msh, subdomain_data=self.cmesh.facet_tags,
                                    metadata={"quadrature_degree": 2})(FACET_TAGS["limbus"])
            residual += kappa * ufl.dot(self.u, N) * ufl.dot(v, N) * ds_limbus
        self.L = dolfinx.fem.form(residual, jit_options=JIT_OPTIONS)
        self.a = dolfinx.fem.form(ufl.derivative(residual, self.u, du), jit_options=JIT_OPTIONS)
        self.L_pressure = dolfinx.fem.form(self._pressure_form, jit_options=JIT_OPTIONS)
        self.energy_form = dolfinx.fem.form(energy, jit_options=JIT_OPTIONS)

    def set_materials(self, materials: Materials) -> None:
        """Change the material parameters in place (no recompilation). The fibre dispersion
        profile is fixed at construction."""
        for name, const in self._matrix_constants.items():
            const.value = getattr(materials.matrix, name)
        for name, const in getattr(self, "_fibre_constants", {}).items():
            const.value = getattr(materials.vb_fibres, name)
        if self.trusses is not None:
            self.trusses.laws = materials
        self.materials = materials

    def damage_function(self):
        """The damage field d as a scalar Function in the displacement's degree (for output)."""
        import dolfinx
        import ufl

        space = dolfinx.fem.functionspace(self.cmesh.mesh, ("Lagrange", self.params.degree))
        d = dolfinx.fem.Function(space, name="damage")
        if self.damage.active:
            X = ufl.SpatialCoordinate(self.cmesh.mesh)
            d.interpolate(dolfinx.fem.Expression(self.damage.ufl(X), space.element.interpolation_points))
        return d

    # -- boundary conditions ---------------------------------------------------------------
    def _boundary_conditions(self):
        import dolfinx

        msh, tags = self.cmesh.mesh, self.cmesh.facet_tags
        fdim = msh.topology.dim - 1
        limbus_dofs = dolfinx.fem.locate_dofs_topological(self.V, fdim, tags.find(FACET_TAGS["limbus"]))
        if self.limbus == "pinned":  # the posterior limbus ring: limbus dofs on the posterior surface
            posterior = dolfinx.fem.locate_dofs_topological(self.V, fdim, tags.find(FACET_TAGS["posterior"]))
            limbus_dofs = np.intersect1d(limbus_dofs, posterior).astype(np.int32)
        zero = np.zeros(3, dtype=dolfinx.default_scalar_type)
        if self.limbus == "roller":  # no Dirichlet dofs on the limbus (penalty in the forms)
            limbus_dofs = np.zeros(0, dtype=np.int32)
        bcs = [dolfinx.fem.dirichletbc(zero, limbus_dofs, self.V)]
        for name, comp in (("symmetry_x", 0), ("symmetry_y", 1)):
            facets = tags.find(FACET_TAGS[name])
            if self.cmesh.comm.allreduce(len(facets)) == 0:
                continue
            dofs = dolfinx.fem.locate_dofs_topological(self.V.sub(comp), fdim, facets)
            bcs.append(dolfinx.fem.dirichletbc(dolfinx.default_scalar_type(0), dofs, self.V.sub(comp)))
        return bcs

    def grid_node_of_dof(self) -> np.ndarray:
        """Local block dof -> grid node index (-1 for the non-vertex dofs of q2)."""
        geom = self.cmesh.mesh.geometry.dofmaps[0]
        out = np.full(self.V.dofmap.index_map.size_local + self.V.dofmap.index_map.num_ghosts, -1, dtype=np.int64)
        out[self.V.dofmap.list[:, :geom.shape[1]].ravel()] = self.cmesh.node_grid_index[geom.ravel()]
        return out

    # -- residual and Jacobian ---------------------------------------------------------------
    def set_iop_mmHg(self, iop_mmHg: float) -> None:
        self.pressure.value = iop_mmHg * MMHG_TO_MPA

    def _set_state(self, x) -> None:
        from petsc4py import PETSc

        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(self.u.x.petsc_vec)
        self.u.x.scatter_forward()

    def residual(self, x, b) -> None:
        """b = R(x) = internal - external forces; Dirichlet rows hold x - g.

        No lifting: every Dirichlet value here is zero and x satisfies the conditions (Newton
        and DR never move those dofs), so the lifting term A (g - x) vanishes."""
        from petsc4py import PETSc
        import dolfinx.fem.petsc as fp

        self._set_state(x)
        with b.localForm() as bl:
            bl.set(0.0)
        fp.assemble_vector(b, self.L)
        if self.trusses is not None:
            with b.localForm() as bl:
                self.trusses.add_residual(bl.array, self.u.x.array)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fp.set_bc(b, self.bcs, x0=x, alpha=-1.0)

    def jacobian(self, x, J) -> None:
        """J = dR/du at x (ECM + follower load + trusses), unit rows/columns for Dirichlet dofs."""
        import dolfinx.fem.petsc as fp

        self._set_state(x)
        J.zeroEntries()
        fp.assemble_matrix(J, self.a, bcs=self.bcs, diag=1.0)
        J.assemble()
        if self.trusses is not None:
            self.trusses.add_tangent(J, self.u.x.array, self.bc_dofs)

    def create_matrix(self):
        import dolfinx.fem.petsc as fp
        return fp.create_matrix(self.a)

    def create_vector(self):
        import dolfinx.fem.petsc as fp
        return fp.create_vector(self.V)

    def external_force_norm(self) -> float:
        """||F_ext||_2 of the IOP at the current state (Dirichlet dofs excluded)."""
        from petsc4py import PETSc
        import dolfinx.fem.petsc as fp

        b = fp.assemble_vector(self.L_pressure)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fp.set_bc(b, self.bcs, alpha=0.0)
        norm = b.norm()
        b.destroy()
        return norm

    def cfl_mass_vector(self, time_step: float, rule: str = "3d"):
        """The CFL fictitious mass, row-lumped: rule 'paper' is the paper's rho_e = E_e dt^2/h_e^2
        (h_e the shortest edge: the 1-D bar's limit), rule '3d' is rho_e = E_e dt^2 sum_i 1/h_i^2
        over the cell's three edge directions, the Q1 hexahedron's bound (its highest mode moves
        in all three at once; the paper's rule is unstable on the N_M = 26 mesh, tests/test_dr_cornea.py).

        E_e is the ECM's P-wave modulus K + 4/3 (mu1 + mu2) (the fastest wave of the solid; the
        trusses' stiffness is deliberately not in it, as in the paper). Dirichlet dofs get the
        mean mass (their residual is zero anyway)."""
        from petsc4py import PETSc
        import dolfinx
        import dolfinx.fem.petsc as fp
        import ufl

        mat = self.materials.matrix
        modulus = mat.bulk_MPa + 4.0 / 3.0 * (mat.mu1_MPa + mat.mu2_MPa)
        v = ufl.TestFunction(self.V)
        if rule == "paper":
            inv_h2 = 1.0 / ufl.MinCellEdgeLength(self.cmesh.mesh) ** 2
        else:  # reference-to-physical Jacobian columns ~ the edge vectors along the local axes
            # CFL_3D_SAFETY: the power-iterated lambda_max(M^-1 K) dt^2 is 4.15 at N_M = 26 with
            # factor 1 (the limit is 4): the Q1 tangent slightly exceeds the wave-speed estimate
            Jac = ufl.Jacobian(self.cmesh.mesh)
            inv_h2 = CFL_3D_SAFETY * sum(1.0 / ufl.inner(Jac[:, i], Jac[:, i]) for i in range(3))
        rho = modulus * time_step**2 * inv_h2
        md = {"quadrature_degree": self.params.quadrature_degree}
        form = dolfinx.fem.form(rho * ufl.inner(ufl.as_vector([1.0, 1.0, 1.0]), v) * ufl.dx(metadata=md))
        m = fp.assemble_vector(form)
        m.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        mean = m.sum() / m.getSize()
        with m.localForm() as ml:
            owned = ml.array[: self.V.dofmap.index_map.size_local * 3]
            owned[self.bc_dofs[self.bc_dofs < len(owned)]] = mean
        return m

    # -- observables -----------------------------------------------------------------------
    def _apex_dofs(self):
        """Local owned block dofs of the anterior and posterior apex nodes (or -1)."""
        grid = self.cmesh.grid
        n, nl = grid.params.n_meridian, grid.params.n_layers
        g = self.grid_node_of_dof()[: self.V.dofmap.index_map.size_local]
        ijs = np.where((g >= 0)[:, None], grid.node_ijs[g], -1)
        centre = (2 * ijs[:, 0] == n) & (2 * ijs[:, 1] == n)
        top = np.nonzero(centre & (ijs[:, 2] == nl))[0]
        bottom = np.nonzero(centre & (ijs[:, 2] == 0))[0]
        return top, bottom

    def _node_value(self, dofs, values):
        from mpi4py import MPI
        local = values[dofs[0]] if len(dofs) else np.zeros(3)
        return self.cmesh.comm.allreduce(np.where(len(dofs), 1, 0) * local, op=MPI.SUM)

    def apex_displacement_mm(self) -> float:
        """z-displacement of the anterior apex node (mm, positive anteriorly)."""
        top, _ = self._apex_dofs()
        return float(self._node_value(top, self.u.x.array.reshape(-1, 3))[2])

    def central_thickness_mm(self) -> float:
        """Deformed distance between the anterior and posterior apex nodes (mm)."""
        top, bottom = self._apex_dofs()
        grid_ids = self.grid_node_of_dof()
        X = np.where((grid_ids >= 0)[:, None], self.cmesh.grid.nodes[grid_ids], 0.0)
        pos = X + self.u.x.array.reshape(-1, 3)
        return float(np.linalg.norm(self._node_value(top, pos) - self._node_value(bottom, pos)))

    def set_displacement_from_grid(self, displacement: np.ndarray) -> None:
        """Set u from an array in grid node order (every rank passes the whole array)."""
        g = self.grid_node_of_dof()
        if np.any(g < 0):
            raise ValueError("vertex values do not determine a q2 displacement")
        self.u.x.array[:] = np.asarray(displacement)[g].ravel()
        self.u.x.scatter_forward()

    # -- gathered state (rank 0 gets arrays in grid node order, other ranks None) --------------
    def gather_displacement(self):
        n_owned = self.V.dofmap.index_map.size_local
        grid_ids = self.grid_node_of_dof()[:n_owned]
        values = self.u.x.array.reshape(-1, 3)[:n_owned]
        vertex = grid_ids >= 0
        grid_ids, values = grid_ids[vertex], values[vertex]
        parts = self.cmesh.comm.gather((grid_ids, values.copy()), root=0)
        if parts is None:
            return None
        out = np.zeros((len(self.cmesh.grid.nodes), 3))
        for ids, vals in parts:
            out[ids] = vals
        return out

    def gather_truss_state(self):
        """(stretch, force) of every truss in trusswork order, on rank 0."""
        if self.trusses is None:
            return None
        stretch, force = self.trusses.stretch_and_force(self.u.x.array)
        parts = self.cmesh.comm.gather((self.trusses.index, stretch, force), root=0)
        if parts is None:
            return None
        n = len(self.trusswork.kind)
        out_s, out_f = np.ones(n), np.zeros(n)
        for idx, st, fo in parts:
            out_s[idx], out_f[idx] = st, fo
        return out_s, out_f
