"""A damage grown in place (CorneaModel.set_damage_severity, for a damage progression) is the
model built with the scaled damage field: residual and tangent alike, without recompiling."""

import numpy as np
import pytest
from petsc4py import PETSc

from cornea_fenicsx.constitutive.damage import DamageParameters

DAMAGE = DamageParameters(d_max=0.9, radius_mm=2.0, centre_x_mm=0.0, centre_y_mm=0.0)


def _state(model):
    """A smooth bulge satisfying the clamped limbus, with 5 mmHg applied."""
    model.set_iop_mmHg(5.0)
    X = model.V.tabulate_dof_coordinates()
    r2 = X[:, 0] ** 2 + X[:, 1] ** 2
    bulge = np.zeros((len(X), 3))
    bulge[:, 2] = 0.05 * np.maximum(0.0, 1.0 - r2 / 36.0)
    x = model.create_vector()
    with x.localForm() as xl:
        xl.array[:] = bulge.ravel()[: len(xl.array)]
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    x.array[np.asarray(model.bc_dofs)[np.asarray(model.bc_dofs) < len(x.array)]] = 0.0
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    return x


@pytest.mark.parametrize("kind", ["coupled", "variance-based"])
@pytest.mark.parametrize("severity", [0.0, 0.5])
def test_severity_scales_the_damage_field(small_model, kind, severity):
    grown = small_model(kind=kind, damage=DAMAGE, n_meridian=8, symmetry="quarter")
    grown.set_damage_severity(severity)
    assert grown.damage_severity == severity
    scaled = DamageParameters(d_max=severity * DAMAGE.d_max, radius_mm=2.0, centre_x_mm=0.0, centre_y_mm=0.0)
    built = small_model(kind=kind, damage=scaled, n_meridian=8, symmetry="quarter")
    vectors = []
    for model in (grown, built):
        x, b = _state(model), model.create_vector()
        model.residual(x, b)
        J = model.create_matrix()
        model.jacobian(x, J)
        vectors.append((b, J, x))
    (b1, J1, _), (b2, J2, _) = vectors
    assert b1.norm() > 0
    b1.axpy(-1.0, b2)
    assert b1.norm() <= 1e-12 * b2.norm()
    J1.axpy(-1.0, J2)
    assert J1.norm() <= 1e-12 * J2.norm()
    for b, J, x in vectors:
        for obj in (b, J, x):
            obj.destroy()
