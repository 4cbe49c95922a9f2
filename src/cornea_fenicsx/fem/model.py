"""The coupled multiscale cornea model: the continuum's forms (ECM, VB fibres, IOP follower
load; `forms.py`) plus the trusswork (custom assembly; `truss_assembly.py`), with the limbus
and symmetry conditions (`boundary.py`).

Solvers see it only through the protocol of `solvers/protocol.py`: `residual`, `jacobian`,
`set_state`, `state`, `create_vector`/`create_matrix` (the caller owns and destroys what they
return), `external_force_norm` and `load_parameter`.
"""

from __future__ import annotations

import dolfinx
import dolfinx.fem.petsc as fp
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..constitutive.crosslinking import CrosslinkingParameters
from ..constitutive.damage import DamageParameters
from ..constitutive.materials import Materials
from ..microstructure.trusswork import build_trusswork
from .boundary import boundary_conditions, dirichlet_dofs
from .crosslinking import truss_factors
from .dofmap import GridDofMap
from .forms import CorneaForms, damage_field
from .mesh import CorneaMesh
from .nullspace import rigid_body_modes
from .observables import ModelObservables
from .parameters import MMHG_TO_MPA, SYMMETRIC_TANGENT_LIMBUS, ModelParameters, check_limbus
from .truss_assembly import TrussAssembler


class CorneaModel(ModelObservables):
    """Forms, boundary conditions and truss assembly on one cornea mesh.

    limbus: 'clamped' (every limbus node fixed, the ex vivo protocol), 'pinned' (only the
    posterior limbus ring fixed: the section rotates freely, no bending moment) or 'roller'
    (u.nu = 0 on the limbus face by a penalty: with radial node columns on a sphere the cap is a
    sector of the full shell, the analytic verification of docs/accuracy.md).
    damage: the keratoconus field scaling k1, epsilon, mu1, mu2 (never K); crosslinking: the
    CXL field stiffening them (never K), times the damage factor (fem/crosslinking.py).
    Call `close()` when done: it destroys the PETSc objects the model holds."""

    def __init__(self, cornea_mesh: CorneaMesh, materials: Materials = Materials(),
                 params: ModelParameters = ModelParameters(), limbus: str = "clamped",
                 damage: DamageParameters = DamageParameters(),
                 crosslinking: CrosslinkingParameters = CrosslinkingParameters()):
        self.cmesh, self.materials, self.params = cornea_mesh, materials, params
        self.limbus, self.damage, self.crosslinking = check_limbus(limbus), damage, crosslinking
        msh = cornea_mesh.mesh
        self.V = dolfinx.fem.functionspace(msh, ("Lagrange", params.degree, (3,)))
        self.u = dolfinx.fem.Function(self.V, name="displacement")
        self._increment = None  # a displacement increment with ghosts (stretch_limited_fraction)
        self._shortest_truss = None  # mm, over all ranks
        self.pressure = dolfinx.fem.Constant(msh, 0.0)  # MPa
        self.forms = CorneaForms(cornea_mesh, self.u, self.pressure, materials, params, damage, limbus,
                                 crosslinking)
        self.bcs = boundary_conditions(self.V, cornea_mesh, limbus)
        self.bc_dofs = dirichlet_dofs(self.bcs)
        self.dofmap = GridDofMap(cornea_mesh, self.V)
        self.trusswork = build_trusswork(cornea_mesh.grid)
        self.trusses = None
        if params.kind == "coupled":
            mid = self.trusswork.midpoints(cornea_mesh.grid.nodes)
            self._truss_damage = damage.at(mid[:, 0], mid[:, 1])  # d at each truss's midpoint
            # the CXL factor at each truss's midpoint (k1 for collagen, epsilon for crosslinks)
            self._truss_treatment = truss_factors(crosslinking, cornea_mesh.grid, self.trusswork)
            self.trusses = TrussAssembler(cornea_mesh, self.V, self.dofmap, self.trusswork, materials,
                                          area_scale=(1.0 - self._truss_damage) * self._truss_treatment)

    @property
    def comm(self):
        return self.cmesh.comm

    @property
    def state(self) -> PETSc.Vec:
        """The displacement's own PETSc vector (read it; change it with `set_state`)."""
        return self.u.x.petsc_vec

    @property
    def load_parameter(self) -> float:
        """The IOP in MPa: what the load stepping varies."""
        return float(self.pressure.value)

    @property
    def tangent_is_symmetric(self) -> bool:
        """Whether the assembled tangent J is symmetric (to round-off), so that Newton's direct
        solver may factor it as LDLᵀ (`solvers/newton_options.py`): True for the limbus
        'clamped' and 'pinned', False for 'roller'.

        The ECM, the VB fibres and the trusses derive from a stored energy (symmetric second
        derivatives), and the Dirichlet rows and columns are unit ones. The follower IOP load
        is not the gradient of a potential in general: its tangent has an antisymmetric part,
        a line integral of p (Δu × δu) along the boundary of the loaded posterior surface. It
        vanishes when that boundary does not move: clamped and pinned both fix the posterior
        limbus ring, and on a symmetry plane both u and δu lie in the plane, like the edge, so
        the triple product is zero. The load is then p times the derivative of the enclosed
        volume, and on bilinear facets with 2x2 Gauss points (exact for its biquadratic
        integrand) the discrete tangent is symmetric too ('q2' measured alike). With the
        'roller' limbus the ring slides (u.nu = 0 only): the load is not conservative and J is
        not symmetric. tests/fem/test_tangent_symmetry.py measures ||J - J^T||_F / ||J||_F for
        every kind, limbus and symmetry: ~1e-16 clamped and pinned, ~5e-6 roller at 15 mmHg."""
        return self.limbus in SYMMETRIC_TANGENT_LIMBUS

    def set_load_parameter(self, p: float) -> None:
        """Make p (the IOP, MPa) the current load."""
        self.pressure.value = p

    def load_vector(self, x: PETSc.Vec, f: PETSc.Vec) -> None:
        """f = -dR/dp at x: the IOP's force per unit pressure (N/MPa; a follower load, so it
        depends on x), zero in the Dirichlet rows. R is linear in p, so this is exact at any p
        (also at p = 0, where dividing the assembled load by p would fail)."""
        self.set_state(x)
        with f.localForm() as fl:
            fl.set(0.0)
        fp.assemble_vector(f, self.forms.load_per_unit_pressure)
        f.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fp.set_bc(f, self.bcs, alpha=0.0)

    def set_iop_mmHg(self, iop_mmHg: float) -> None:
        self.pressure.value = iop_mmHg * MMHG_TO_MPA

    def set_damage_severity(self, severity: float) -> None:
        """d = severity × the scene's damage field, in place (no recompilation): 0 the healthy
        cornea, 1 the scene's keratoconus; for a damage progression at a fixed IOP."""
        self.forms.damage_severity.value = float(severity)
        if self.trusses is not None:
            self.trusses.set_area_scale((1.0 - float(severity) * self._truss_damage) * self._truss_treatment)

    @property
    def damage_severity(self) -> float:
        return float(self.forms.damage_severity.value)

    def set_materials(self, materials: Materials) -> None:
        """Change the material parameters in place (no recompilation). The fibre dispersion
        profile is fixed at construction."""
        self.forms.set_materials(materials)
        if self.trusses is not None:
            self.trusses.laws = materials
        self.materials = materials

    def set_state(self, x: PETSc.Vec) -> None:
        """u = x (x's ghosts are updated first)."""
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(self.u.x.petsc_vec)
        self.u.x.scatter_forward()

    def stretch_limited_fraction(self, x: PETSc.Vec, dx: PETSc.Vec, limit: float) -> float:
        """α ≤ 1 such that x + α dx changes no truss's stretch by more than `limit`, to first
        order: limit / the largest change |λ(x + dx) − λ(x)|, or 1 (also without trusses).
        Collective. DR shortens its steps by it (`strain_limit`). Most steps are far shorter
        than the limit: the bound |Δλ| ≤ 2√3 ‖dx‖∞ / L_min then spares the per-truss work."""
        if self.trusses is None:
            return 1.0
        if self._shortest_truss is None:
            local = float(self.trusses.L.min()) if len(self.trusses.L) else np.inf
            self._shortest_truss = self.comm.allreduce(local, op=MPI.MIN)
        if 2.0 * np.sqrt(3.0) * dx.norm(PETSc.NormType.INFINITY) <= limit * self._shortest_truss:
            return 1.0
        self.set_state(x)
        if self._increment is None:
            self._increment = dolfinx.fem.Function(self.V)
        owned = dx.getArray(readonly=True)  # copied as numpy: no PETSc Vec of the Function's
        self._increment.x.array[:len(owned)] = owned
        self._increment.x.scatter_forward()
        local = self.trusses.largest_stretch_change(self.u.x.array, self._increment.x.array)
        change = self.comm.allreduce(local, op=MPI.MAX)
        return limit / change if change > limit else 1.0

    def residual(self, x, b) -> None:
        """b = R(x) = internal - external forces; Dirichlet rows hold x - g.

        No lifting: every Dirichlet value here is zero and x satisfies the conditions (Newton
        and DR never move those dofs), so the lifting term A (g - x) vanishes."""
        self.set_state(x)
        with b.localForm() as bl:
            bl.set(0.0)
        fp.assemble_vector(b, self.forms.residual)
        if self.trusses is not None:
            with b.localForm() as bl:
                self.trusses.add_residual(bl.array, self.u.x.array)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fp.set_bc(b, self.bcs, x0=x, alpha=-1.0)

    def jacobian(self, x, J) -> None:
        """J = dR/du at x (ECM + follower load + trusses), unit rows/columns for Dirichlet dofs."""
        self.set_state(x)
        J.zeroEntries()
        fp.assemble_matrix(J, self.forms.jacobian, bcs=self.bcs, diag=1.0)
        J.assemble()
        if self.trusses is not None:
            self.trusses.add_tangent(J, self.u.x.array, self.bc_dofs)

    def matrix_free_tangent(self):
        """The tangent's action and column blocks without its matrix, at a state of their own
        (`matrix_free.MatrixFreeTangent`; compiles the action's form: collective)."""
        from .matrix_free import MatrixFreeTangent

        return MatrixFreeTangent(self)

    def create_matrix(self) -> PETSc.Mat:
        """A new matrix with the Jacobian's sparsity (the caller destroys it)."""
        return fp.create_matrix(self.forms.jacobian)

    def create_vector(self) -> PETSc.Vec:
        """A new ghosted vector on the displacement's layout (the caller destroys it)."""
        return fp.create_vector(self.V)

    def external_force_norm(self) -> float:
        """||F_ext||_2 of the IOP at the current state (Dirichlet dofs excluded)."""
        b = fp.assemble_vector(self.forms.pressure_load)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fp.set_bc(b, self.bcs, alpha=0.0)
        norm = b.norm()
        b.destroy()
        return norm

    def rigid_body_modes(self):
        """The six rigid-body modes as a PETSc near-nullspace (for GAMG), and the dolfinx vectors
        holding them (keep them alive as long as the nullspace)."""
        return rigid_body_modes(self.V)

    def column_blocks(self) -> np.ndarray:
        """Global block id of every owned dof: the node columns through the thickness (all dofs
        of the N_L + 1 nodes with the same grid indices (i, j), on whichever ranks they are
        owned). A non-vertex dof (q2) gets its node's own block."""
        imap = self.V.dofmap.index_map
        bs = self.V.dofmap.index_map_bs
        g = self.dofmap.node_of_dof[: imap.size_local]
        grid = self.cmesh.grid
        ij = grid.node_ijs[np.maximum(g, 0), :2].astype(np.int64)
        key = ij[:, 0] * (grid.params.n_meridian + 1) + ij[:, 1]
        other = g < 0
        key[other] = (grid.params.n_meridian + 1) ** 2 + imap.local_range[0] + np.nonzero(other)[0]
        return np.repeat(key, bs)

    def damaged_dofs(self) -> np.ndarray:
        """Global indices of the owned dofs of the nodes where the damage field is > 0 (at
        their reference in-plane position); none without damage. DR's V-cycle solves them
        exactly (solvers/dynamic_relaxation/region_smoother.py)."""
        imap, bs = self.V.dofmap.index_map, self.V.dofmap.index_map_bs
        if not self.damage.active:
            return np.zeros(0, dtype=np.int64)
        g = self.dofmap.node_of_dof[: imap.size_local]
        xy = self.cmesh.grid.nodes[np.maximum(g, 0), :2]
        blocks = np.nonzero((self.damage.at(xy[:, 0], xy[:, 1]) > 0.0) & (g >= 0))[0]
        return (bs * (imap.local_range[0] + blocks[:, None]) + np.arange(bs)).ravel().astype(np.int64)

    def damage_function(self):
        """The damage field d as a scalar Function in the displacement's degree (for output)."""
        return damage_field(self.cmesh, self.params.degree, self.damage)

    def close(self) -> None:
        """Destroy the PETSc objects the model owns (the truss tangent's COO matrix)."""
        if self.trusses is not None:
            self.trusses.close()
