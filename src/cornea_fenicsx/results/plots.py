"""The PNG figures of a run, each written atomically; call on one rank (or in the plot worker,
`plot_server.py`). They are drawn on kept Figures with fixed layouts (`canvas.py`), on
backgrounds rendered once where a figure's frame can be known before its data: a map's extent,
the IOP-apex plot's rounded limits (`prepare_iop_apex`, from the level before the last), the SI
section's reference line (`prepare_si_profile`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.clinical import ZONE_MM
from ..analysis.optics import power_maps
# (_KEPT, LINE_LAYOUTS, png_bytes and warm_up are the plot worker's and the tests' through this module)
from .canvas import (_KEPT, LINE_LAYOUTS, MAP_AXES, MAP_COLORBAR, PLOT_AXES, figure,  # noqa: F401
                     kept_figure, png_bytes, render_background, save_figure, save_on_background, warm_up)


def label_map(ax, title: str) -> None:
    """Label an en-face map (x NT, y SI, equal axes) and title it. Ticks every 2 mm: a map's
    time is mostly its ticks and their labels."""
    from matplotlib.ticker import MultipleLocator

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MultipleLocator(2.0))
    ax.set_aspect("equal")
    ax.set_xlabel("x, nasal-temporal (mm)")
    ax.set_ylabel("y, superior-inferior (mm)")
    ax.set_title(title)


def finish_map(fig, ax, path: Path, title: str) -> None:
    """Label a map (`label_map`) on a Figure of its own and write it atomically."""
    label_map(ax, title)
    save_figure(fig, path, tight=False)


def _save_kept_map(fig, ax, cax, path: Path, title: str) -> None:
    """Label the map and write it atomically on its background: the frame, the x and y ticks
    and labels and the colour bar's frame, rendered once per process and extent (the
    reference maps, drawn during the solve, leave them for the last level's maps); the data,
    the title and the colour bar's ticks drawn on it."""
    label_map(ax, title)
    # in zorder, as a full draw would: the frames after the data (which would cover half their
    # lines' width), the legend after the frames
    dynamic = [*ax.collections, *ax.lines, *ax.spines.values(), ax.title, *([ax.legend_] if ax.legend_ else [])]
    bar = [*cax.collections, *cax.spines.values(), cax.yaxis]
    key = (ax.get_xlim(), ax.get_ylim())  # (autoscaled to the data here)
    ax.apply_aspect()  # the axes' box for these limits, as a draw would set it
    save_on_background(fig, key, [(ax, dynamic), (cax, bar)], path)


LIMIT_STEP = 1.04  # the ratio between successive rounded extents of a plot's axis


def rounded_limits(lo: float, hi: float) -> tuple[float, float]:
    """Axis limits for data in [lo, hi]: an extent rounded up to a power of LIMIT_STEP, at
    least 6 % over the data's, from 3 % of it below lo. Data within 4 % of each other get the
    same limits, so that a background rendered from a prediction of the data serves the data
    (the ticks are matplotlib's own, within the limits)."""
    span = hi - lo if hi > lo else 1.0
    extent = LIMIT_STEP ** np.ceil(np.log(1.06 * span) / np.log(LIMIT_STEP))
    return float(lo - 0.03 * extent), float(lo + 0.97 * extent)


def _iop_apex_frame(title: str, apex_mm, iop_mmHg):
    """The kept IOP-apex Figure labelled, with the rounded limits of the data (from the
    origin): (fig, ax, its background's key)."""
    apex, iop = np.r_[0.0, apex_mm], np.r_[0.0, iop_mmHg]
    fig, ax = kept_figure("iop_apex")
    limits = rounded_limits(apex.min(), apex.max()), rounded_limits(iop.min(), iop.max())
    ax.set_xlim(limits[0])
    ax.set_ylim(limits[1])
    ax.set_xlabel("apex displacement (mm)")
    ax.set_ylabel("IOP (mmHg)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return fig, ax, (*limits, title)


def prepare_iop_apex(title: str, apex_mm, iop_mmHg) -> None:
    """Render the IOP-apex plot's background for the data predicted (to no file): the plot
    worker does it during the last level, so that the plot of it is drawn on its background."""
    fig, ax, key = _iop_apex_frame(title, apex_mm, iop_mmHg)
    render_background(fig, key, [(ax, list(ax.spines.values()))])


def plot_iop_apex(path: Path, steps: list[dict], title: str, limit_points=()) -> None:
    """IOP against apex displacement. A path-following run's unstable stretches (steps with
    `stable` false) are dashed and its limit points (dicts with iop_mmHg and
    apex_displacement_mm, as summary.json lists them) marked."""
    iop = np.array([0.0] + [s["iop_mmHg"] for s in steps])
    apex = np.array([0.0] + [s["apex_displacement_mm"] for s in steps])
    unstable = np.array([False] + [s.get("stable") is False for s in steps])
    points = [(p["apex_displacement_mm"], p["iop_mmHg"]) for p in limit_points]
    fig, ax, key = _iop_apex_frame(title, [*apex, *(a for a, _ in points)], [*iop, *(p for _, p in points)])
    if unstable.any():
        for k in range(1, len(iop)):  # a segment is dashed where it ends on an unstable point
            ax.plot(apex[k - 1:k + 1], iop[k - 1:k + 1], "--" if unstable[k] else "-", color="tab:blue")
        ax.plot(apex[~unstable], iop[~unstable], "o", color="tab:blue", ms=4, label="stable")
        ax.plot(apex[unstable], iop[unstable], "o", mfc="none", color="tab:blue", ms=4, label="unstable")
    else:
        ax.plot(apex, iop, "o-")
    for k, (a, p) in enumerate(points):
        ax.plot(a, p, "rx", ms=9, mew=2, label="limit point" if k == 0 else None)
        ax.annotate(f"{p:.2f} mmHg", (a, p), textcoords="offset points", xytext=(-8, 8), ha="right",
                    fontsize=8, color="tab:red")
    if unstable.any() or points:
        ax.legend(loc="lower right", fontsize=8)
    dynamic = [*ax.lines, *ax.texts, *ax.spines.values(), *([ax.legend_] if ax.legend_ else [])]
    save_on_background(fig, key, [(ax, dynamic)], path)


def si_section(grid, displacement: np.ndarray | None):
    """Anterior and posterior lines of the SI meridian section (x = 0): (y, z) arrays, sorted
    by y and mirrored to y < 0 for a quarter model."""
    n, nl = grid.params.n_meridian, grid.params.n_layers
    ijs = grid.node_ijs
    x = grid.nodes + (0 if displacement is None else displacement)
    lines = {}
    for name, s in (("anterior", nl), ("posterior", 0)):
        sel = (2 * ijs[:, 0] == n) & (ijs[:, 2] == s)
        y, z = x[sel, 1], x[sel, 2]
        if grid.params.symmetry == "quarter":
            y, z = np.concatenate([-y[::-1], y]), np.concatenate([z[::-1], z])
        order = np.argsort(y, kind="stable")
        lines[name] = (y[order], z[order])
    return lines


def _bounds(lines) -> np.ndarray:
    """[[y min, z min], [y max, z max]] of section lines."""
    points = np.concatenate([np.column_stack(line) for line in lines.values()])
    return np.array([points.min(axis=0), points.max(axis=0)])


def _equal_scale_limits(ax, box) -> np.ndarray:
    """Limits [[x0, y0], [x1, y1]] that hold `box` ([[y min, z min], [y max, z max]] of the
    section, padded 5 %) at the same scale on both axes of `ax`'s fixed rectangle: the shorter
    side widened about its centre (what equal aspect with adjustable data limits does, here
    with no warning that both limits are set)."""
    pad = 0.05 * (box[1, 0] - box[0, 0])
    lo, hi = box[0] - pad, box[1] + pad
    width, height = ax.get_position().size * ax.figure.get_size_inches()
    span = np.maximum(hi - lo, (hi - lo)[::-1] * np.array([width / height, height / width]))
    centre = 0.5 * (lo + hi)
    return np.array([centre - 0.5 * span, centre + 0.5 * span])


def _si_frame(grid, deformed=None):
    """The kept SI-section Figure labelled, with the reference section (dashed) and limits
    from it at equal scale, widened where the `deformed` lines would leave them: (fig, ax, its
    background's key)."""
    fig, ax = kept_figure("si_profile")
    reference = si_section(grid, None)
    for name, (y, z) in reference.items():
        ax.plot(y, z, "--", color="k", lw=1, label="reference" if name == "anterior" else None)
    ax.set_xlabel("y, superior-inferior (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title("SI meridian section")
    box = _bounds(reference)
    limits = _equal_scale_limits(ax, box)
    if deformed is not None:
        shown = _bounds(deformed)
        if np.any(shown[0] < limits[0]) or np.any(shown[1] > limits[1]):
            limits = _equal_scale_limits(ax, np.array([np.minimum(box[0], shown[0]), np.maximum(box[1], shown[1])]))
    ax.set_xlim(limits[:, 0])
    ax.set_ylim(limits[:, 1])
    lines = np.concatenate([np.ravel(line) for line in reference.values()])
    return fig, ax, (tuple(limits.ravel()), hash(lines.tobytes()))


def prepare_si_profile(grid) -> None:
    """Render the SI section's background (the frame and the reference section) to no file:
    the plot worker does it during the solve."""
    fig, ax, key = _si_frame(grid)
    render_background(fig, key, [(ax, list(ax.spines.values()))])


def plot_si_profile(path: Path, grid, displacement: np.ndarray, iop_mmHg: float) -> None:
    deformed = si_section(grid, displacement)
    fig, ax, key = _si_frame(grid, deformed)
    static = list(ax.lines)
    for name, (y, z) in deformed.items():
        ax.plot(y, z, "-", color="tab:red", lw=1, label=f"{iop_mmHg:g} mmHg" if name == "anterior" else None)
    ax.legend(loc="lower center")
    dynamic = [line for line in ax.lines if line not in static] + [*ax.spines.values(), ax.legend_]
    save_on_background(fig, key, [(ax, dynamic)], path)


def _colorbar(cax, contours, label: str) -> None:
    """The filled contours' colour bands as a bar on the map's kept axes `cax`, labelled on the
    right with at most 7 ticks. Drawn here, not by matplotlib's Colorbar, which clears and
    rebuilds its axes (and their ticks) at every figure."""
    from matplotlib.ticker import MaxNLocator

    levels = np.asarray(contours.levels, dtype=float)
    cax.pcolormesh([0.0, 1.0], levels, np.asarray(contours.cvalues, dtype=float)[:, None],
                   cmap=contours.cmap, norm=contours.norm)
    cax.set_xlim(0.0, 1.0)
    cax.set_ylim(levels[0], levels[-1])
    cax.set_xticks([])
    cax.yaxis.tick_right()
    cax.yaxis.set_label_position("right")
    cax.yaxis.set_major_locator(MaxNLocator(7))
    cax.set_ylabel(label)


def plot_power_map(path, power_map, title: str, marker=None) -> None:
    """PNG of the map with a colour bar in dioptres (0.5 D bands, steep = red, as topographers
    draw them); `marker` (x, y) mm marks e.g. Kmax. Written atomically; call on one rank."""
    p = power_map.power_D
    lo, hi = np.nanmin(p), np.nanmax(p)
    step = max(0.5, 0.5 * np.ceil((hi - lo) / 30 / 0.5))  # at most ~30 bands
    levels = np.arange(np.floor(lo / step) * step, hi + step, step)
    if len(levels) < 2:
        levels = np.array([lo - 0.5 * step, lo + 0.5 * step])
    fig, ax, cax = kept_figure("map")
    cs = ax.contourf(power_map.x_mm, power_map.y_mm, p, levels=levels, cmap="jet")
    _colorbar(cax, cs, f"{power_map.kind} power (D)")
    if marker is not None:
        ax.plot(*marker, "k+", ms=12, mew=2)
    _save_kept_map(fig, ax, cax, path, title)


def plot_thickness_map(path, pachymetry, title: str,
                       zone_diameter_mm: float | None = None) -> None:
    """PNG of the thickness map in µm (the clinical unit) with the thinnest point (of the
    zone) marked. Written atomically (temporary file, then rename); call on one rank."""
    t_um = 1000.0 * pachymetry.thickness_mm
    fig, ax, cax = kept_figure("map")
    cs = ax.contourf(pachymetry.x_mm, pachymetry.y_mm, t_um, levels=20, cmap="viridis")  # nice steps
    _colorbar(cax, cs, "thickness (µm)")
    thin = pachymetry.thinnest(zone_diameter_mm)
    ax.plot(thin.x_mm, thin.y_mm, "r+", ms=12, mew=2, label=f"thinnest {1000 * thin.thickness_mm:.1f} µm")
    ax.legend(loc="upper right", fontsize=8)
    _save_kept_map(fig, ax, cax, path, title)


def plot_fit(path: Path, data, result) -> None:
    fig, ax = figure((5, 4), PLOT_AXES)
    if data.sd_mm is not None:
        ax.errorbar(data.apex_mm, data.iop_mmHg, xerr=data.sd_mm, fmt="o", label="data")
    else:
        ax.plot(data.apex_mm, data.iop_mmHg, "o", label="data")
    ax.plot(np.r_[0, result.model_apex], np.r_[0, data.iop_mmHg], "-", label="fit")
    ax.set_xlabel("apex displacement (mm)")
    ax.set_ylabel("IOP (mmHg)")
    ax.legend()
    ax.grid(alpha=0.3)
    save_figure(fig, path, tight=False)


CLINICAL_MAPS = ("axial", "tangential", "pachymetry")


def plot_clinical_maps(outdir: Path, label: str, state, kinds=CLINICAL_MAPS) -> None:
    """The maps of a clinical state (`analysis.clinical.state_or_error`: the anterior surface
    analysed and the pachymetry), `kinds` of CLINICAL_MAPS: power_{axial,tangential}_{label}.png
    (Kmax marked on the tangential map; both from one evaluation of the surface's derivatives)
    and pachymetry_{label}.png. None where the state is an error (a mesh too coarse to fit)."""
    if not isinstance(state, tuple):
        return
    surf, thick = state
    powers = [kind for kind in kinds if kind != "pachymetry"]
    # (no sampling of the surface for a pachymetry map alone: its grid is the thickness's own)
    for kind, pm in (power_maps(surf.surface, powers, diameter_mm=ZONE_MM) if powers else {}).items():
        marker = (surf.kmax.x_mm, surf.kmax.y_mm) if kind == "tangential" else None
        plot_power_map(outdir / f"power_{kind}_{label}.png", pm, f"{kind} power, {label}", marker)
    if "pachymetry" in kinds:
        plot_thickness_map(outdir / f"pachymetry_{label}.png", thick, f"thickness, {label}", ZONE_MM)


def plot_progression(path: Path, steps: list[dict]) -> None:
    """A damage progression (steps with `d_max`): apex displacement, the cone's tangential power
    and the thinnest point against the severity d_max, at the IOP of the progression."""
    damage = [s for s in steps if "d_max" in s]
    d = [0.0] + [s["d_max"] for s in damage]
    start = [s for s in steps if "d_max" not in s]
    apex = [start[-1]["apex_displacement_mm"] if start else np.nan] + [s["apex_displacement_mm"] for s in damage]
    clinical = [s.get("clinical", {}) for s in damage]
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.2))
    axes = [fig.add_axes((0.07 + 0.33 * k, 0.16, 0.25, 0.72)) for k in range(3)]
    axes[0].plot(d, apex, "o-")
    axes[0].set_ylabel("apex displacement (mm)")
    axes[1].plot(d[1:], [c.get("kmax_D", np.nan) for c in clinical], "o-", color="tab:red", label="Kmax (5 mm)")
    axes[1].plot(d[1:], [c.get("cone_power_D", np.nan) for c in clinical], "s--", color="tab:orange", ms=4,
                 label="at the largest rise (8 mm)")
    axes[1].set_ylabel("tangential power (D)")
    axes[1].legend(fontsize=7)
    axes[2].plot(d[1:], [c.get("thinnest_um", np.nan) for c in clinical], "o-", color="tab:green")
    axes[2].set_ylabel("thinnest point (µm)")
    iop = damage[-1]["iop_mmHg"] if damage else float("nan")
    for ax in axes:
        ax.set_xlabel("damage severity d_max")
        ax.grid(alpha=0.3)
    axes[1].set_title(f"damage progression at {iop:g} mmHg", fontsize=10)
    save_figure(fig, path, tight=False)


# ----------------------------------------------------------------------------- treatments

def plot_treatment_profiles(path: Path, sections: list, iop_mmHg: float) -> None:
    """SI meridian sections before and after a treatment (`cornea treat`): `sections` is a list
    of (label, grid, displacement or None, style, colour), each drawn with `si_section`."""
    fig, ax = figure((7, 3.4), (0.10, 0.15, 0.86, 0.72))
    for label, grid, disp, style, colour in sections:
        for name, (y, z) in si_section(grid, disp).items():
            ax.plot(y, z, style, color=colour, lw=1, label=label if name == "anterior" else None)
    ax.set_xlabel("y, superior-inferior (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="lower center", fontsize=8)
    ax.set_title(f"SI meridian section, pre and post treatment ({iop_mmHg:g} mmHg)")
    save_figure(fig, path, tight=False)


def plot_difference_map(path: Path, x_mm, y_mm, values, title: str, label: str, marker=None) -> None:
    """An en-face map of a post − pre difference on a diverging scale centred on 0 (blue:
    less, red: more). x_mm, y_mm: 1-d axes of a regular grid (values[iy, ix], NaN off the
    zone) or 2-d node positions (a grid's columns)."""
    v = np.asarray(values, dtype=float)
    span = float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 0.0
    span = span if span > 0 else 1.0
    levels = np.linspace(-span, span, 21)
    fig, ax = figure((5.5, 4.6), MAP_AXES)
    cs = ax.contourf(x_mm, y_mm, v, levels=levels, cmap="RdBu_r", extend="neither")
    fig.colorbar(cs, cax=fig.add_axes(MAP_COLORBAR), label=label)
    if marker is not None:
        ax.plot(*marker, "k+", ms=12, mew=2)
    finish_map(fig, ax, path, title)
