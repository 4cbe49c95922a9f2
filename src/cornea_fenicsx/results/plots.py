"""The PNG figures of a run, each written atomically; call on one rank (or in the plot worker,
`plot_server.py`). They are drawn on matplotlib's Agg canvas (`matplotlib.figure.Figure`, no
pyplot: no global state, no screen) with fixed layouts: `bbox_inches="tight"` would draw every
figure twice to measure it, and a run's figures are the same every time."""

from __future__ import annotations

import io
import weakref
from pathlib import Path

import numpy as np

from ..analysis.clinical import ZONE_MM
from ..analysis.optics import power_maps
from .files import atomic_write_bytes

DPI = 130
# axes and colour bar rectangles (left, bottom, width, height) in figure fractions
_MAP_AXES, _MAP_COLORBAR = (0.13, 0.11, 0.64, 0.80), (0.80, 0.11, 0.035, 0.80)
_PLOT_AXES = (0.15, 0.13, 0.80, 0.78)


def figure(size_in, rect=None):
    """A Figure on the Agg canvas (matplotlib imported here, on first use) and its axes at
    `rect`, or with the default subplot layout when rect is None."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=size_in)
    ax = fig.add_axes(rect) if rect is not None else fig.add_subplot()
    return fig, ax


# The run's figures have fixed layouts, so a process keeps one Figure per layout and redraws it:
# matplotlib then builds each axis's ticks, and measures their labels, once per process instead
# of at every figure (most of a map's time). The plot worker warms them (`warm_up`) while the
# model is solved; the figures of the last level, which the run waits for, are then redraws.
_KEPT: dict[str, tuple] = {}
_LAYOUTS = {"map": ((5.5, 4.6), (_MAP_AXES, _MAP_COLORBAR)), "iop_apex": ((5, 4), (_PLOT_AXES,)),
            "si_profile": ((7, 3.2), ((0.10, 0.15, 0.86, 0.74),))}


def kept_figure(layout: str):
    """(fig, axes...) of a fixed layout: this process's kept Figure, emptied of what the last
    figure drew on it, or a new one on its own Agg canvas, which keeps its renderer."""
    if layout in _KEPT:
        fig, *axes = _KEPT[layout]
        for ax in axes:
            _empty(ax)
        return (fig, *axes)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    size_in, rects = _LAYOUTS[layout]
    fig = Figure(figsize=size_in, dpi=DPI)
    FigureCanvasAgg(fig)
    _KEPT[layout] = kept = (fig, *[fig.add_axes(r) for r in rects])
    return kept


LINE_LAYOUTS = ("iop_apex", "si_profile")


def warm_up(stop=lambda: False, layouts=None) -> None:
    """Draw each kept layout (of `layouts`, default all) that no figure drew yet once, to no
    file, so that its ticks and renderer exist: the plot worker does it while the model is
    solved. Before each layout `stop()` is asked whether to end here (figures are waiting:
    the worker draws them instead, a cold layout costing less than a warm-up)."""
    for layout in _LAYOUTS if layouts is None else layouts:
        if layout in _KEPT:
            continue
        if stop():
            return
        fig, ax, *_ = kept_figure(layout)
        ax.plot([-4.0, 4.0], [-4.0, 4.0])
        fig.canvas.draw()


def _empty(ax) -> None:
    """Remove what was drawn on a kept axes and forget its data limits; keep its ticks."""
    for artist in [*ax.lines, *ax.collections, *ax.texts, *ax.patches, *ax.images]:
        artist.remove()
    if ax.legend_ is not None:
        ax.legend_.remove()
    ax.ignore_existing_data_limits = True
    ax.set_autoscale_on(True)
    ax.set_prop_cycle(None)  # the next line's colour is the first again


def save_figure(fig, path: Path, tight: bool = True) -> None:
    """Write fig as PNG atomically. tight: crop to the drawn extent (draws the figure twice);
    the run's own figures have fixed layouts and pass False."""
    if not tight:
        atomic_write_bytes(path, _rgb_png(fig))
        return
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def _rgb_png(fig) -> bytes:
    """The figure drawn at DPI on its Agg canvas, as an RGB PNG."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    fig.set_dpi(DPI)
    canvas.draw()
    return _png_of_canvas(canvas)


def _png_of_canvas(canvas) -> bytes:
    """What the Agg canvas holds, as an RGB PNG."""
    from matplotlib import __version__

    return png_bytes(np.asarray(canvas.buffer_rgba()), f"matplotlib version{__version__}, https://matplotlib.org/")


def png_bytes(rgb: np.ndarray, software: str = "") -> bytes:
    """An 8-bit RGB image (rows, columns, 3 or 4: an alpha channel is dropped) as PNG, written
    here: rows unfiltered, deflate at level 3. A figure is mostly flat colour, so this is
    smaller than Pillow's adaptive filters and 2.5x faster (the figure's opaque background
    needs no alpha channel either)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    h, w, _ = rgb.shape
    rows = np.empty((h, 1 + 3 * w), dtype=np.uint8)  # each row: filter type 0, then its pixels
    rows[:, 0] = 0
    rows[:, 1:].reshape(h, w, 3)[...] = rgb[..., :3]  # one copy, also from RGBA (no reshape copy)
    text = chunk(b"tEXt", b"Software\0" + software.encode("latin-1")) if software else b""
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + text
            + chunk(b"IDAT", zlib.compress(rows, 3)) + chunk(b"IEND", b""))  # (rows: no bytes copy)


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


# A kept map Figure's backgrounds: what does not change between maps of the same extent (the
# frame, the x and y ticks and labels, the colour bar's frame), rendered once per process and
# extent; the reference maps, drawn during the solve, leave them for the last level's maps.
_BACKGROUNDS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _save_kept_map(fig, ax, cax, path: Path, title: str) -> None:
    """Label the map and write it atomically: its background (see _BACKGROUNDS) restored, or
    rendered if this extent is new, then the data, the title and the colour bar's ticks on it."""
    label_map(ax, title)
    # drawn on the background in zorder, as a full draw would: the frames after the data (which
    # would cover half their lines' width), the legend after the frames
    dynamic = [*ax.collections, *ax.lines, *ax.spines.values(), ax.title, *([ax.legend_] if ax.legend_ else [])]
    bar = [*cax.collections, *cax.spines.values(), cax.yaxis]
    for artist in dynamic + bar:
        artist.set_animated(True)  # left out of canvas.draw(): the background
    canvas = fig.canvas
    key = (ax.get_xlim(), ax.get_ylim())  # (autoscaled to the data here)
    ax.apply_aspect()  # the axes' box for these limits, as a draw would set it
    backgrounds = _BACKGROUNDS.setdefault(fig, {})
    if key in backgrounds:
        canvas.restore_region(backgrounds[key])
    else:
        canvas.draw()
        backgrounds[key] = canvas.copy_from_bbox(fig.bbox)
    for axes, artists in ((ax, dynamic), (cax, bar)):
        for artist in sorted(artists, key=lambda a: a.get_zorder()):
            axes.draw_artist(artist)
    atomic_write_bytes(path, _png_of_canvas(canvas))


def plot_iop_apex(path: Path, steps: list[dict], title: str, limit_points=()) -> None:
    """IOP against apex displacement. A path-following run's unstable stretches (steps with
    `stable` false) are dashed and its limit points (dicts with iop_mmHg and
    apex_displacement_mm, as summary.json lists them) marked."""
    iop = np.array([0.0] + [s["iop_mmHg"] for s in steps])
    apex = np.array([0.0] + [s["apex_displacement_mm"] for s in steps])
    unstable = np.array([False] + [s.get("stable") is False for s in steps])
    fig, ax = kept_figure("iop_apex")
    if unstable.any():
        for k in range(1, len(iop)):  # a segment is dashed where it ends on an unstable point
            ax.plot(apex[k - 1:k + 1], iop[k - 1:k + 1], "--" if unstable[k] else "-", color="tab:blue")
        ax.plot(apex[~unstable], iop[~unstable], "o", color="tab:blue", ms=4, label="stable")
        ax.plot(apex[unstable], iop[unstable], "o", mfc="none", color="tab:blue", ms=4, label="unstable")
    else:
        ax.plot(apex, iop, "o-")
    for point in limit_points:
        ax.plot(point["apex_displacement_mm"], point["iop_mmHg"], "rx", ms=9, mew=2,
                label="limit point" if point is limit_points[0] else None)
        ax.annotate(f"{point['iop_mmHg']:.2f} mmHg", (point["apex_displacement_mm"], point["iop_mmHg"]),
                    textcoords="offset points", xytext=(-8, 8), ha="right", fontsize=8, color="tab:red")
    if unstable.any() or len(limit_points):
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xlabel("apex displacement (mm)")
    ax.set_ylabel("IOP (mmHg)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    save_figure(fig, path, tight=False)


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


def plot_si_profile(path: Path, grid, displacement: np.ndarray, iop_mmHg: float) -> None:
    fig, ax = kept_figure("si_profile")
    for label, disp, style in (("reference", None, "--"), (f"{iop_mmHg:g} mmHg", displacement, "-")):
        for name, (y, z) in si_section(grid, disp).items():
            ax.plot(y, z, style, color="k" if disp is None else "tab:red", lw=1,
                    label=label if name == "anterior" else None)
    ax.set_xlabel("y, superior-inferior (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="lower center")
    ax.set_title("SI meridian section")
    save_figure(fig, path, tight=False)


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
    fig, ax = figure((5, 4), _PLOT_AXES)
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
    fig, ax = figure((5.5, 4.6), _MAP_AXES)
    cs = ax.contourf(x_mm, y_mm, v, levels=levels, cmap="RdBu_r", extend="neither")
    fig.colorbar(cs, cax=fig.add_axes(_MAP_COLORBAR), label=label)
    if marker is not None:
        ax.plot(*marker, "k+", ms=12, mew=2)
    finish_map(fig, ax, path, title)
