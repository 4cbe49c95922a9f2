"""The canvas of the run's figures (`plots.py` draws them): matplotlib's Agg canvas
(`matplotlib.figure.Figure`, no pyplot: no global state, no screen) with fixed layouts, a kept
Figure per layout, backgrounds rendered once and drawn on, and PNGs encoded here, each written
atomically. `bbox_inches="tight"` would draw every figure twice to measure it, and a run's
figures are the same every time."""

from __future__ import annotations

import io
import weakref
from pathlib import Path

import numpy as np

from .files import atomic_write_bytes

DPI = 130
# axes and colour bar rectangles (left, bottom, width, height) in figure fractions
MAP_AXES, MAP_COLORBAR = (0.13, 0.11, 0.64, 0.80), (0.80, 0.11, 0.035, 0.80)
PLOT_AXES = (0.15, 0.13, 0.80, 0.78)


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
_LAYOUTS = {"map": ((5.5, 4.6), (MAP_AXES, MAP_COLORBAR)), "iop_apex": ((5, 4), (PLOT_AXES,)),
            "si_profile": ((7, 3.2), ((0.10, 0.15, 0.86, 0.74),))}
LINE_LAYOUTS = ("iop_apex", "si_profile")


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


# A kept Figure's backgrounds: what does not change between its figures of the same key (the
# frame, the ticks and labels, a title, a reference line), rendered once per process and key.
_BACKGROUNDS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def render_background(fig, key, layers) -> None:
    """Render the kept Figure without the `layers`' artists ((axes, artists) pairs: what
    changes between its figures) and keep it as its background for `key`, once."""
    backgrounds = _BACKGROUNDS.setdefault(fig, {})
    for _, artists in layers:
        for artist in artists:
            artist.set_animated(True)  # left out of canvas.draw(): the background
    if key not in backgrounds:
        fig.canvas.draw()
        backgrounds[key] = fig.canvas.copy_from_bbox(fig.bbox)


def save_on_background(fig, key, layers, path: Path) -> None:
    """Write the kept Figure atomically: its background for `key` (`render_background`, which
    renders it if it is new), then the `layers`' artists on it, each axes' in zorder, as a full
    draw would draw them (the caller lists them in the order they were added)."""
    render_background(fig, key, layers)
    fig.canvas.restore_region(_BACKGROUNDS[fig][key])
    for axes, artists in layers:
        for artist in sorted(artists, key=lambda a: a.get_zorder()):
            axes.draw_artist(artist)
    atomic_write_bytes(path, _png_of_canvas(fig.canvas))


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
