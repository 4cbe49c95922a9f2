"""What a centred in-plane field (the keratoconus damage, the cross-linking zone) says about
the model's symmetry planes: a mixin for frozen parameter dataclasses with `active`,
`centre_x_mm` and `centre_y_mm`."""

from __future__ import annotations

from ..errors import InputError


class CentredZone:
    @property
    def symmetric_about_x0(self) -> bool:
        """Mirror symmetry about x = 0 (a half model stays valid)."""
        return not self.active or self.centre_x_mm == 0.0

    @property
    def symmetric_about_y0(self) -> bool:
        """Mirror symmetry about y = 0 too (with x = 0: a quarter model stays valid)."""
        return not self.active or self.centre_y_mm == 0.0

    def require_part(self, symmetry: str, table: str) -> None:
        """InputError naming mesh.symmetry where an explicit half or quarter model would cut this
        field ([table]) off its mirror planes ('auto' picks a part it allows)."""
        if symmetry in ("half", "quarter") and not self.symmetric_about_x0:
            raise InputError("mesh.symmetry", f"'{symmetry}' needs {table}.centre_x_mm = 0 (the field must be "
                             "mirror-symmetric about x = 0); use 'full' or 'auto'")
        if symmetry == "quarter" and not self.symmetric_about_y0:
            raise InputError("mesh.symmetry", f"'quarter' needs {table}.centre_y_mm = 0 (mirror symmetry about "
                             "y = 0 too); use 'half', 'full' or 'auto'")
