"""What a run (`workflows.run.Job`) hands its plot worker, when and where: the last level's
figures as soon as it converges, the line plots' backgrounds during the solve, the clinical
states whose maps the worker draws, and the jobs shared out between the worker and its
partner by their costs. A mixin of `Job`, whose state it reads (scene, steps, plotter, the
grid shown)."""

from __future__ import annotations

from ..results.plot_worker import RESULT, Pending


class RunFigures:
    """The figure scheduling of a `Job` (rank 0 submits; the plotter is the Job's)."""

    def _submit_final_figures(self) -> None:
        """The figures of the last converged level (rank 0), submitted as soon as it is known
        to be the last, so that they are drawn while the run writes its tables and closes. The
        line plots go first, beside the worker, when two processes draw: they need no clinical
        state, and are drawn while the worker computes it."""
        grid, final = self._shown(self.displacements[-1])
        plotter, beside = self.plotter, self.drawing >= 2
        lines = self._line_jobs(grid, final) if plotter is not None else []
        if beside and lines:
            plotter.submit_beside(lines)
        final_state = None
        if self.scene.output.clinical:
            final_state = self._clinical_state(final, "final", lines)
        elif lines and not beside:
            plotter.submit_batch(lines)
        self._final = grid, final, final_state

    def _curve_title(self, grid) -> str:
        return f"{self.scene.model.kind}, N_M={grid.params.n_meridian}, N_L={grid.params.n_layers}"

    def _submitter(self, lines: bool):
        """On rank 0 with a plot worker: a callable that runs (function, args, cost) jobs in
        order in one drawing process: with `lines`, the one that draws the last level's line
        plots (the worker's partner, else the worker), else the worker; None without one."""
        if not self.rank0 or self.plotter is None or not self.plotter.in_background:
            return None
        return self.plotter.submit_beside if lines and self.drawing >= 2 else self.plotter.submit_batch

    def _prepare_lines(self, jobs: list) -> None:
        """Render backgrounds of the last level's line plots (`plots.prepare_*` jobs) in the
        process that will draw them, while the model is solved; nothing without a worker,
        which would draw them in line at the same cost."""
        if (submit := self._submitter(True)) is not None:
            submit(jobs)

    def _prepare_iop_apex(self) -> None:
        """At the level before the last of a load ramp: the IOP-apex plot's background for the
        last level's apex extrapolated along the secant of the last two levels, then 1 % either
        side of it (its limits are rounded in steps of 4 %: the prediction's background, and
        the next one's if the prediction lies near a step; dropped once the last level's
        figures wait, `plot_server.optional`)."""
        steps = self.steps
        p_last = self.scene.loading.levels()[-1]
        (a0, p0), (a1, p1) = [(0.0, 0.0), *[(s["apex_displacement_mm"], s["iop_mmHg"]) for s in steps]][-2:]
        predicted = a1 + (a1 - a0) * (p_last - p1) / (p1 - p0) if p1 != p0 else a1
        apex, iop = [s["apex_displacement_mm"] for s in steps], [s["iop_mmHg"] for s in steps] + [p_last]
        title = self._curve_title(self._shown_grid())
        self._prepare_lines([("prepare_iop_apex", (title, apex + [predicted * f], iop), 0.5) for f in (1.0, 0.99, 1.01)])

    def _line_jobs(self, grid, final) -> list:
        """The plot jobs of the last level's line plots (IOP-apex, the SI profile, a damage
        progression)."""
        title = self._curve_title(grid)
        prepared = self.path is None and self.progression is None  # (`_prepare_iop_apex`)
        jobs = [("plot_iop_apex", (self.outdir / "iop_apex.png", list(self.steps), title,
                                   self.path.limit_points if self.path is not None else []),
                 self._PREPARED_IOP_APEX_COST if prepared else 1.0),
                ("plot_si_profile", (self.outdir / "si_profile.png", grid, final, self.steps[-1]["iop_mmHg"]),
                 self._PREPARED_SI_COST)]
        if self.progression is not None:
            jobs.append(("plot_progression", (self.outdir / "progression.png", list(self.steps)), 1.5))
        return jobs

    def _clinical_state(self, displacement, label: str, lines: list = ()) -> Pending:
        """The clinical state (`analysis.clinical.state_or_error`) of the shown grid at
        `displacement` (None: the reference), pending: the plot worker computes it and then
        draws its maps (and the last level's line plots `lines`, if not already drawn beside
        it); without a worker it is computed here."""
        grid = self._shown_grid()
        if self.plotter is None:
            from ..analysis.clinical import state_or_error

            value = state_or_error(grid, displacement)
            return Pending(lambda: value)
        beside = self.drawing >= 2
        own, next_to = self._map_jobs(label, sum(cost for *_, cost in lines) if beside else None)
        # the reference's maps are drawn during the solve: one drawing process at a time, the
        # solve has the other core (overlap: ~30 ms of its time otherwise)
        return self.plotter.compute("analysis.clinical:state_or_error", (grid, displacement),
                                    own + ([] if beside else list(lines)),
                                    parallel=max(1, self.drawing - beside), beside=next_to,
                                    overlap=displacement is not None)

    # a figure's drawing time relative to a line plot's full draw (~45 ms here, on a kept
    # layout): the two power maps (one job: they share the surface's derivatives; split, each
    # would sample it, and two processes finish no sooner), the pachymetry map, the clinical
    # state the worker computes first, and the line plots on their prepared backgrounds
    _POWER_MAPS_COST, _PACHYMETRY_COST, _STATE_COST = 2.0, 0.85, 0.45
    _PREPARED_IOP_APEX_COST, _PREPARED_SI_COST = 0.3, 0.45

    def _map_jobs(self, label: str, lines_cost: float | None = None) -> tuple[list, list]:
        """(the worker's jobs, the jobs beside it) that draw a clinical state's maps. The
        pachymetry map goes beside the worker when exactly two processes draw and its partner,
        busy with line plots of `lines_cost`, would still be done with it first."""
        powers = ("plot_clinical_maps", (self.outdir, label, RESULT, ("axial", "tangential")), self._POWER_MAPS_COST)
        pachy = ("plot_clinical_maps", (self.outdir, label, RESULT, ("pachymetry",)), self._PACHYMETRY_COST)
        if lines_cost is None or self.drawing != 2:
            return [powers, pachy], []
        worker = self._STATE_COST + self._POWER_MAPS_COST
        if max(lines_cost + self._PACHYMETRY_COST, worker) < max(lines_cost, worker + self._PACHYMETRY_COST):
            return [powers], [pachy]
        return [powers, pachy], []
