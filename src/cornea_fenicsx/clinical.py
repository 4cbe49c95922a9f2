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

from pathlib import Path

import numpy as np

from . import optics, pachymetry
from .output import VTU_HEADER, atomic_write_text, vtk_array, vtu_cells

ZONE_MM = 8.0
KMAX_ZONE_MM = 5.0


def _state(grid, displacement, symmetry, highest_order: int = 10):
    """Fit the anterior surface with the highest Zernike order (<= 10) the mesh has enough
    points for, so coarse meshes get a smoother, still overdetermined fit."""
    from .errors import InputError

    positions = grid.nodes + (0.0 if displacement is None else displacement)
    points = optics.anterior_points(grid, positions)
    for order in range(highest_order, 1, -1):
        try:
            surface = optics.analyse_anterior(points, order, symmetry=symmetry, kmax_zone_mm=KMAX_ZONE_MM)
            break
        except InputError as err:
            if "points" not in str(err) or order == 2:
                raise
    return surface, pachymetry.thickness_map(grid, positions)


def clinical_report(grid, displacement, damaged: bool, outdir: Path | None = None) -> dict:
    """Optics and pachymetry, reference and deformed; PNG maps into outdir if given."""
    symmetry = grid.params.symmetry
    report, surfaces = {}, {}
    for label, disp in (("reference", None), ("final", displacement)):
        surf, thick = _state(grid, disp, symmetry)
        surfaces[label] = surf.surface
        thin = thick.thinnest(ZONE_MM)
        report[label] = {**surf.as_dict(), "thinnest": {"thickness_mm": thin.thickness_mm, "x_mm": thin.x_mm,
                                                        "y_mm": thin.y_mm, "zone_diameter_mm": ZONE_MM},
                         "central_thickness_mm": thick.central_thickness_mm(grid.params.n_meridian)}
        if outdir is not None:
            for kind in ("axial", "tangential"):
                pm = optics.power_map(surf.surface, kind, diameter_mm=ZONE_MM)
                marker = (surf.kmax.x_mm, surf.kmax.y_mm) if kind == "tangential" else None
                optics.plot_power_map(outdir / f"power_{kind}_{label}.png", pm, f"{kind} power, {label}", marker)
            pachymetry.plot_thickness_map(outdir / f"pachymetry_{label}.png", thick, f"thickness, {label}", ZONE_MM)
    if damaged:
        report["cone"] = cone(surfaces["reference"], surfaces["final"])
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


def anterior_surface_vtu(grid, displacement) -> str:
    """The anterior surface (quads on the reference nodes, displacement as point data) with the
    axial and tangential power and the column thickness of the last level at its nodes."""
    positions = grid.nodes + displacement
    surf, thick = _state(grid, displacement, grid.params.symmetry)
    quads = grid.facets["anterior"]
    ids = np.unique(quads)
    local = np.full(len(grid.nodes), -1)
    local[ids] = np.arange(len(ids))
    x, y = positions[ids, 0], positions[ids, 1]
    axial = optics.power_D(surf.surface, x, y, "axial")
    tangential = optics.power_D(surf.surface, x, y, "tangential")
    by_column = np.full((grid.params.n_meridian + 1,) * 2, np.nan)
    by_column[thick.i.ravel(), thick.j.ravel()] = thick.thickness_mm.ravel()
    t = by_column[grid.node_ijs[ids, 0], grid.node_ijs[ids, 1]]

    point_data = [vtk_array(displacement[ids], "Float64", "displacement", 3), vtk_array(axial, "Float64", "axial_power_D"),
                  vtk_array(tangential, "Float64", "tangential_power_D"), vtk_array(t, "Float64", "thickness_mm")]
    return (VTU_HEADER + f'<UnstructuredGrid><Piece NumberOfPoints="{len(ids)}" NumberOfCells="{len(quads)}">\n'
            f"<Points>{vtk_array(grid.nodes[ids], 'Float64', components=3)}</Points>\n"
            + vtu_cells(local[quads], 9)
            + '<PointData Vectors="displacement">\n' + "\n".join(point_data)
            + "\n</PointData>\n</Piece></UnstructuredGrid></VTKFile>\n")


def write_anterior_surface(path: Path, grid, displacement) -> None:
    atomic_write_text(path, anterior_surface_vtu(grid, displacement))
