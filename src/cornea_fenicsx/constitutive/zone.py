"""What a centred in-plane field (the keratoconus damage, the cross-linking zone) says about
the model's symmetry planes: a mixin for frozen parameter dataclasses with `active`,
`centre_x_mm` and `centre_y_mm`."""

from __future__ import annotations


class CentredZone:
    @property
    def symmetric_about_x0(self) -> bool:
        """Mirror symmetry about x = 0 (a half model stays valid)."""
        return not self.active or self.centre_x_mm == 0.0

    @property
    def symmetric_about_y0(self) -> bool:
        """Mirror symmetry about y = 0 too (with x = 0: a quarter model stays valid)."""
        return not self.active or self.centre_y_mm == 0.0
