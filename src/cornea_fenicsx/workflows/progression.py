"""A damage progression (`damage.progression_steps = N`): first pressurise, then degrade.

The cornea is pressurised through the IOP levels with no damage, then, at the last level's IOP,
the keratoconus grows in place (`CorneaModel.set_damage_severity`): its severity rises from 0
to the scene's field (d_max) in N equal steps, each solved like a load level (cut-backs
included). Every step is recorded with its `d_max` and clinical numbers: how much
degeneration the tissue withstands at organ level. If equilibrium is lost on the way (the step
cannot be solved however small, the last converged severity is the critical one), the run has
its answer: status "critical-damage", exit 0. "Stable up to d_max" is a result too.
"""

from __future__ import annotations

import numpy as np

from ..solvers.stepping import LoadSteppingFailure, ramp


class DamageProgression:
    """The damage phase of a run: `start(steps)` sets the severity the run resumes at;
    `run(...)` ramps it; `critical` (the failure, or None) and `report()` afterwards."""

    def __init__(self, scene, model):
        self.scene, self.model = scene, model
        self.n_steps = scene.damage.progression_steps
        self.d_max = scene.damage.d_max
        self.iop_mmHg = scene.loading.levels()[-1]
        self.n_pressure = len(scene.loading.levels())
        self.critical: LoadSteppingFailure | None = None
        self.severity = 0.0

    def start(self, steps: list[dict]) -> None:
        """The severity at the last recorded step (0 while the IOP is still being raised)."""
        done = [s["damage_severity"] for s in steps if "damage_severity" in s]
        self.severity = done[-1] if done else 0.0
        self.model.set_damage_severity(self.severity)

    def severities(self) -> list[float]:
        levels = [k / self.n_steps for k in range(1, self.n_steps + 1)]
        return [s for s in levels if s > self.severity + 1e-12]

    def run(self, solver, on_level, max_cutbacks: int, max_substeps: int, start_increment=None) -> None:
        """Ramp the severity at the last IOP; a step lost for good ends it as `critical`."""
        def as_level(rec):
            self.severity = rec.iop_mmHg  # ramp's variable is the severity here
            rec.path = {"damage_severity": self.severity, "d_max": self.severity * self.d_max}
            rec.iop_mmHg = self.iop_mmHg
            on_level(rec)

        try:
            ramp(self.severities(), self.model.set_damage_severity, solver, max_cutbacks=max_cutbacks,
                 max_substeps=max_substeps, on_level=as_level, start_iop=self.severity,
                 start_increment=start_increment)
        except LoadSteppingFailure as err:
            self.critical = err

    def report(self) -> dict:
        """summary.json's `damage_progression` block."""
        out = {"iop_mmHg": self.iop_mmHg, "steps": self.n_steps, "d_max": self.d_max,
               "stable_up_to_d_max": self.severity * self.d_max, "critical_d_max": None,
               "not_reached_d_max": None}
        if self.critical is not None:  # (the last converged sub-step lies beyond the last level)
            out["stable_up_to_d_max"] = out["critical_d_max"] = self.critical.iop_reached * self.d_max
            out["not_reached_d_max"] = self.critical.iop_target * self.d_max
            out["reason"] = self.critical.result.reason
        return out


def clinical_snapshot(grid, displacement, reference_state, damaged: bool) -> dict:
    """The clinical numbers of one progression step: Kmax, the cone's power and its rise, the
    thinnest point (µm), or the error of a mesh too coarse to fit."""
    from ..analysis.clinical import anterior_state, clinical_report

    try:
        final = anterior_state(grid, displacement, grid.params.symmetry)
        report = clinical_report(grid, displacement, damaged, {"reference": reference_state, "final": final})
    except (ValueError, np.linalg.LinAlgError) as err:
        return {"error": f"{type(err).__name__}: {err}"}
    snapshot = {"kmax_D": report["final"]["kmax"]["power_D"],
                "thinnest_um": 1000.0 * report["final"]["thinnest"]["thickness_mm"]}
    if "cone" in report:
        snapshot.update(cone_power_D=report["cone"]["power_D"], cone_power_rise_D=report["cone"]["power_rise_D"])
    return snapshot
