"""Clinical outputs of a run: keratometry (Sim-K, astigmatism, Kmax / the cone) from the anterior
surface and pachymetry (thickness map, thinnest point), reference against the last level.

Conventions (docs/outputs.md): Sim-K from the axial power on the 3 mm ring; Kmax the largest
tangential power within the central 5 mm (Table 1's oblate anterior surface, p = 1.5, steepens
towards the periphery, so a wider zone finds the rim, not a cone); the cone (with damage) where
the tangential power rose most from the reference, within the central 8 mm; thinnest point
within the central 8 mm; keratometric index 1.3375 (P = 337.5 / R[mm] D). Angles TABO:
0 deg = NT (x), 90 deg = SI (y).
"""

from __future__ import annotations

import numpy as np

from . import optics, pachymetry

ZONE_MM = 8.0
KMAX_ZONE_MM = 5.0


def anterior_state(grid, displacement, symmetry, highest_order: int = 10):
    """Fit the anterior surface with the highest Zernike order (<= 10) the mesh has enough
    points for, so coarse meshes get a smoother, still overdetermined fit."""
    positions = grid.nodes + (0.0 if displacement is None else displacement)
    points = optics.anterior_points(grid, positions)
    surface = optics.at_highest_order(
        lambda order: optics.analyse_anterior(points, order, symmetry=symmetry, kmax_zone_mm=KMAX_ZONE_MM),
        highest_order)
    return surface, pachymetry.thickness_map(grid, positions)


def state_or_error(grid, displacement):
    """`anterior_state` of the grid at `displacement` (None: the reference), or the error of a
    mesh too coarse to fit, as a string (the run then reports it instead of the numbers)."""
    try:
        return anterior_state(grid, displacement, grid.params.symmetry)
    except (ValueError, np.linalg.LinAlgError) as err:
        return f"{type(err).__name__}: {err}"


def clinical_states(grid, displacement) -> dict:
    """{'reference': (optics, thickness map), 'final': (...)}: the anterior surface analysed and
    the pachymetry, before loading and at `displacement`."""
    return {label: anterior_state(grid, disp, grid.params.symmetry)
            for label, disp in (("reference", None), ("final", displacement))}


def clinical_report(grid, displacement, damaged: bool, states: dict | None = None) -> dict:
    """Optics and pachymetry, reference and deformed (`states` from `clinical_states`, computed
    here if not given); with damage, the cone."""
    states = clinical_states(grid, displacement) if states is None else states
    report = {}
    for label, (surf, thick) in states.items():
        thin = thick.thinnest(ZONE_MM)
        report[label] = {**surf.as_dict(), "thinnest": {"thickness_mm": thin.thickness_mm, "x_mm": thin.x_mm,
                                                        "y_mm": thin.y_mm, "zone_diameter_mm": ZONE_MM},
                         "central_thickness_mm": thick.central_thickness_mm(grid.params.n_meridian)}
    if damaged:
        report["cone"] = cone(states["reference"][0].surface, states["final"][0].surface)
    return report


def cone(reference, final) -> dict:
    """Where the tangential power rose most (central 8 mm, maps centred on the final apex)."""
    after = optics.power_map(final, "tangential", ZONE_MM, 161)
    before = optics.power_map(reference, "tangential", ZONE_MM, 161, centre=(after.centre_x_mm, after.centre_y_mm))
    rise = after.power_D - before.power_D
    iy, ix = np.unravel_index(np.nanargmax(rise), rise.shape)
    return {"x_mm": float(after.x_mm[ix]), "y_mm": float(after.y_mm[iy]), "power_D": float(after.power_D[iy, ix]),
            "power_rise_D": float(rise[iy, ix]),
            "definition": "largest rise of the tangential power over the reference, central 8 mm"}
