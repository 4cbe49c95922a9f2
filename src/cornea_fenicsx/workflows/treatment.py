"""Treatments in a scene: `[crosslinking]` (constitutive.crosslinking, stiffening the anterior
stroma) and `[surgery]` (geometry.ablation, PRK). The scene's cross-section checks, and the
untreated scene of a treated one. The workflow that applies them, `cornea treat`: treat.py."""

from __future__ import annotations

import dataclasses

from ..errors import InputError
from ..geometry.ablation import check_bed
from .reference import scene_geometry


def check_treatments(scene) -> None:
    """Called by Scene.__post_init__: zones inside the cornea, the matrix stable in the treated
    zone, the residual bed of an ablation, and the symmetry a treatment allows."""
    cxl, surgery = scene.crosslinking, scene.surgery
    if not (cxl.active or surgery.active):
        return
    diameter = 2.0 * scene_geometry(scene).limbus_radius_mm
    if cxl.active:
        if cxl.zone_diameter_mm > diameter * (1 + 1e-12):
            raise InputError("crosslinking.zone_diameter_mm", f"the treated zone must fit in the cornea "
                             f"(diameter {diameter:.4g} mm; got {cxl.zone_diameter_mm:g} mm)")
        m = scene.materials.matrix
        if m.mu1_MPa * cxl.mu1_factor + m.mu2_MPa * cxl.mu2_factor < 0:
            raise InputError("crosslinking.mu2_factor", "would make mu1 + mu2 < 0 in the treated zone "
                             "(an unstable matrix); keep mu1_factor mu1 + mu2_factor mu2 >= 0")
        cxl.require_part(scene.mesh.symmetry, "crosslinking")
    if surgery.active:
        if surgery.ablation_zone_mm > diameter:
            raise InputError("surgery.optical_zone_mm", f"the ablation zone (optical zone + 2 x transition "
                             f"= {surgery.ablation_zone_mm:g} mm) must fit in the cornea (diameter "
                             f"{diameter:.4g} mm)")
        check_bed(surgery, scene_geometry(scene))


def treated(scene) -> bool:
    return scene.crosslinking.active or scene.surgery.active


def untreated(scene):
    """The scene without its treatments (cross-linking off, no surgery): the pre-operative eye."""
    return dataclasses.replace(scene, crosslinking=dataclasses.replace(scene.crosslinking, enabled=False),
                               surgery=dataclasses.replace(scene.surgery, kind="none"))
