"""Cross-linking (`constitutive.crosslinking`) in dolfinx: the depth below the anterior surface
as a Q1 Function, the treatment weight w(X, depth) in UFL, and the trusses' factors.

Depth. The nodal depths are the lengths along the node columns from the anterior node
(`geometry.columns.node_depths`, in the stress-free reference); their Q1 interpolant is the
mesh's own through-thickness coordinate (exact along every column edge, which the trilinear map
keeps straight), so the ECM at a quadrature point and a truss at its midpoint (the mean of its
nodes' depths: the Q1 value at an edge midpoint, and the linear value along a diagonal) see the
same depth the mesh is built with. (The reference anterior sag z_a(x, y) − z would give the
vertical distance instead: too deep by 1/cos θ off the axis, and unknown for an unloaded or
ablated reference given node by node.)

The factors 1 + (f_p − 1) w enter the forms through dolfinx Constants (f_p − 1), so changing
them needs no new kernels; the zone's geometry is compiled in.
"""

from __future__ import annotations

import numpy as np
import ufl

from ..constitutive.crosslinking import CrosslinkingParameters
from ..geometry.columns import node_depths
from ..microstructure.trusswork import COLLAGEN


def depth_function(cornea_mesh):
    """Depth (mm) below the anterior surface as a Q1 (P1 on hexahedra) Function."""
    import dolfinx

    msh = cornea_mesh.mesh
    space = dolfinx.fem.functionspace(msh, ("Lagrange", 1))
    depth = dolfinx.fem.Function(space, name="depth")
    nodal = node_depths(cornea_mesh.grid)
    geom = msh.geometry.dofmaps[0]
    # a P1 space on a degree-1 mesh: a cell's dofs are its geometry nodes, in the same order
    depth.x.array[space.dofmap.list.ravel()] = nodal[cornea_mesh.node_grid_index[geom.ravel()]]
    return depth


def weight_ufl(cxl: CrosslinkingParameters, X, depth):
    """w(X, depth) as UFL: the radial zone (cosine edge) times the depth profile."""
    rho = ufl.sqrt((X[0] - cxl.centre_x_mm) ** 2 + (X[1] - cxl.centre_y_mm) ** 2)
    radius, edge = 0.5 * cxl.zone_diameter_mm, cxl.edge_width_mm
    if edge > 0:
        t = ufl.min_value(ufl.max_value((rho - (radius - 0.5 * edge)) / edge, 0.0), 1.0)
        radial = 0.5 * (1.0 + ufl.cos(np.pi * t))
    else:
        radial = ufl.conditional(ufl.le(rho, radius), 1.0, 0.0)
    depth_um = 1e3 * depth
    along = ufl.exp(-depth_um / cxl.decay_length_um) if cxl.profile == "exponential" else 1.0
    return radial * ufl.conditional(ufl.le(depth_um, cxl.depth_um), along, 0.0)


class CrosslinkingForms:
    """The UFL factors of one mesh: `factor(name)` = 1 + c_name w, c_name a Constant f − 1
    (name in 'k1', 'epsilon', 'mu1', 'mu2'); `set_factors` changes them in place."""

    def __init__(self, cornea_mesh, cxl: CrosslinkingParameters):
        import dolfinx

        msh = cornea_mesh.mesh
        self.depth = depth_function(cornea_mesh)
        self.weight = weight_ufl(cxl, ufl.SpatialCoordinate(msh), self.depth)
        self.constants = {name: dolfinx.fem.Constant(msh, float(f) - 1.0) for name, f in cxl.factors.items()}

    def factor(self, name: str):
        return 1.0 + self.constants[name] * self.weight

    def set_factors(self, cxl: CrosslinkingParameters) -> None:
        for name, f in cxl.factors.items():
            self.constants[name].value = float(f) - 1.0


def truss_factors(cxl: CrosslinkingParameters, grid, trusswork) -> np.ndarray:
    """Every truss's stiffness factor: the collagen k1 factor for collagen, ε for crosslinks,
    at its reference midpoint and mean node depth."""
    if not cxl.active:
        return np.ones(len(trusswork.kind))
    mid = trusswork.midpoints(grid.nodes)
    depth = node_depths(grid)[trusswork.nodes].mean(axis=1)
    collagen = trusswork.kind == COLLAGEN
    return np.where(collagen, cxl.factor("k1", mid[:, 0], mid[:, 1], depth),
                    cxl.factor("epsilon", mid[:, 0], mid[:, 1], depth))
