"""What a treatment changed: pre- against post-operative clinical numbers (`cornea treat`,
docs/treatments.md).

Central power. A PRK cornea has an ablation edge (optical zone plus transition) that the
clinical report's whole-cornea biconic + Zernike(<= 10) fit cannot follow: measured on a rigid
−4 D ablation of Table 1's cornea it misreads the change of the 3 mm Sim-K by ~0.3 D. The mean
central power is therefore the Sim-K mean of a fit of the anterior nodes inside a central zone
(`CENTRAL_ZONE_MM`, inside the optical zone), where the post-operative surface is smooth: on the
same rigid ablation it reads the designed change to 1e-4 D.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry.ablation import STROMA_INDEX
from . import optics
from .clinical import ZONE_MM

CENTRAL_ZONE_MM = 6.0
KERATOMETRIC_PER_STROMA = (optics.KERATOMETRIC_INDEX - 1.0) / (STROMA_INDEX - 1.0)


def central_power(grid, positions=None, zone_mm: float = CENTRAL_ZONE_MM, highest_order: int = 8):
    """Sim-K (3 mm ring, keratometric D) of a fit of the anterior nodes within the central zone
    of diameter zone_mm, with the highest Zernike order the points allow (a mesh too coarse for
    even order 2 there widens the zone by 1 mm steps). `grid` is the whole cornea's (mirror a
    reduced model's first)."""
    everything = optics.anterior_points(grid, positions)
    r = np.hypot(everything[:, 0], everything[:, 1])
    for zone in (zone_mm, zone_mm + 1.0, zone_mm + 2.0, np.inf):  # widened on a coarse mesh only
        pts = everything[r <= 0.5 * zone + 1e-9]
        try:
            return optics.sim_k(optics.at_highest_order(lambda order: optics.fit_anterior_surface(pts, order),
                                                        highest_order))
        except InputError as err:
            if "points" not in str(err) or zone == np.inf:
                raise
    raise AssertionError("unreachable")


def design_radius_mm(grid, positions=None) -> float:
    """The pre-operative anterior radius an ablation is designed on: the keratometric radius of
    the mean central power, 337.5 / K_mean mm."""
    return (optics.KERATOMETRIC_INDEX - 1.0) * 1000.0 / central_power(grid, positions).mean_D


def _delta(pre, post) -> dict:
    return {"pre": pre, "post": post, "delta": None if pre is None or post is None else post - pre}


def comparison(pre: dict, post: dict) -> dict:
    """Δ Sim-K (steep, flat, mean), Δ Kmax and its position, Δ thinnest point and central
    thickness, from two clinical reports' 'final' blocks (analysis.clinical.clinical_report)."""
    block = {"sim_k": {k: _delta(pre["sim_k"][k], post["sim_k"][k]) for k in ("steep_D", "flat_D", "mean_D")}}
    kp, kq = pre["kmax"], post["kmax"]
    block["kmax"] = {"pre": {k: kp[k] for k in ("power_D", "x_mm", "y_mm")},
                     "post": {k: kq[k] for k in ("power_D", "x_mm", "y_mm")},
                     "delta_D": kq["power_D"] - kp["power_D"],
                     "shift_mm": float(np.hypot(kq["x_mm"] - kp["x_mm"], kq["y_mm"] - kp["y_mm"])),
                     "zone_diameter_mm": kp["zone_diameter_mm"]}
    tp, tq = pre["thinnest"], post["thinnest"]
    block["thinnest"] = {"pre": tp, "post": tq, "delta_um": 1e3 * (tq["thickness_mm"] - tp["thickness_mm"])}
    block["central_thickness_mm"] = _delta(pre["central_thickness_mm"], post["central_thickness_mm"])
    return block


def cone_change(pre_surface, post_surface, cone: dict) -> dict:
    """The tangential power at the pre-operative cone (where it rose most under load), pre and
    post, about the same axis (the pre-operative apex)."""
    x, y = cone["x_mm"], cone["y_mm"]
    centre = optics.apex_mm(pre_surface)
    pre = float(optics.power_D(pre_surface, x, y, "tangential", centre))
    post = float(optics.power_D(post_surface, x, y, "tangential", centre))
    return {"x_mm": x, "y_mm": y, "pre_power_D": pre, "post_power_D": post, "delta_D": post - pre,
            "definition": "tangential power at the pre-operative cone (clinical report's cone), "
                          "about the pre-operative apex"}


def prk_outcome(correction_D: float, pre_D: float, post_D: float, rigid_D: float) -> dict:
    """Achieved against intended change of the mean central power (keratometric D): the
    intended is the correction (stroma index) × 0.3375/0.376; rigid: the ablated pre-operative
    loaded surface without any mechanics."""
    intended = correction_D * KERATOMETRIC_PER_STROMA
    achieved, rigid = post_D - pre_D, rigid_D - pre_D
    return {"intended_D": correction_D, "intended_keratometric_D": intended,
            "achieved_keratometric_D": achieved, "achieved_D": achieved / KERATOMETRIC_PER_STROMA,
            "rigid_keratometric_D": rigid, "difference_keratometric_D": achieved - intended,
            "biomechanical_keratometric_D": achieved - rigid,
            "pre_central_power_D": pre_D, "post_central_power_D": post_D,
            "definition": f"Sim-K mean (3 mm ring, n_k = {optics.KERATOMETRIC_INDEX}) of a fit of the anterior "
                          f"nodes within the central {CENTRAL_ZONE_MM:g} mm; intended = correction_D x "
                          f"{KERATOMETRIC_PER_STROMA:.4f} (0.3375/0.376); difference = achieved - intended "
                          "(< 0 for a myopic correction: over-correction)",
            "zone_diameter_mm": CENTRAL_ZONE_MM, "maps_zone_mm": ZONE_MM}


def fit_anterior(grid, positions, highest_order: int = 10):
    """The anterior surface of a grid (any part) at node positions, fitted with the highest
    Zernike order (<= highest_order) its points allow: where an ablation is cut."""
    pts = optics.anterior_points(grid, positions)
    return optics.at_highest_order(lambda order: optics.fit_anterior_surface(pts, order, grid.params.symmetry),
                                   highest_order)
