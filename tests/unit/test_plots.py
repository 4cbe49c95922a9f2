"""The run's figures on kept Figures (results/plots.py): a redraw on a Figure that drew another
figure before gives the same pixels as a first draw, for every kept layout."""

import numpy as np
import pytest
from PIL import Image

from cornea_fenicsx.analysis import optics
from cornea_fenicsx.analysis.pachymetry import thickness_map
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid
from cornea_fenicsx.results import plots

GRID = build_grid(CorneaGeometry(), MeshParameters(26, 3, "quarter"))
# the anterior surface bulges off-centre and the posterior stays: power and thickness both change
BULGE = np.outer(0.05 * GRID.node_ijs[:, 2] / GRID.params.n_layers
                 * np.exp(-np.sum((GRID.nodes[:, :2] - [0.5, 1.0]) ** 2, axis=1)), [0.0, 0.0, 1.0])
STEPS = [{"iop_mmHg": p, "apex_displacement_mm": 0.01 * p ** 0.8} for p in (5.0, 10.0, 15.0)]
PATH = [{**s, "stable": k != 1} for k, s in enumerate(STEPS)]


def _power_map(grid, displacement, kind):
    positions = grid.nodes if displacement is None else grid.nodes + displacement
    surface = optics.fit_anterior_surface(optics.anterior_points(grid, positions))
    return optics.power_map(surface, kind, diameter_mm=8.0, n_samples=61)


FIGURES = {  # two figures per kept layout, which differ in data, colours, legends and titles
    "map": [lambda p: plots.plot_power_map(p, _power_map(GRID, None, "axial"), "axial"),
            lambda p: plots.plot_thickness_map(p, thickness_map(GRID, GRID.nodes + BULGE), "thickness", 9.0),
            lambda p: plots.plot_power_map(p, _power_map(GRID, BULGE, "tangential"), "tangential", (0.1, 0.2))],
    "iop_apex": [lambda p: plots.plot_iop_apex(p, STEPS, "ramp"),
                 lambda p: plots.plot_iop_apex(p, PATH, "path", [{"iop_mmHg": 10.0, "apex_displacement_mm": 0.063}])],
    "si_profile": [lambda p: plots.plot_si_profile(p, GRID, BULGE, 15.0),
                   lambda p: plots.plot_si_profile(p, GRID, 2 * BULGE, 30.0)],
}


def _pixels(path):
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


@pytest.mark.parametrize("layout", sorted(FIGURES))
def test_a_kept_figure_redraws_as_a_new_one(layout, tmp_path):
    first = {}
    for k, draw in enumerate(FIGURES[layout]):
        plots._KEPT.clear()  # a new Figure: the reference
        draw(tmp_path / f"first{k}.png")
        first[k] = _pixels(tmp_path / f"first{k}.png")
    plots._KEPT.clear()
    order = list(range(len(FIGURES[layout])))
    renders = []
    for n, k in enumerate(order[::-1] + order):  # each drawn after the others, on the kept Figure
        draw = FIGURES[layout][k]
        draw(tmp_path / "again.png")
        assert np.array_equal(_pixels(tmp_path / "again.png"), first[k]), (layout, k)
        if n == 0:  # count the full renders of the kept Figure from here on
            (fig, *_), = plots._KEPT.values()
            fig.canvas.draw = lambda draw=fig.canvas.draw: renders.append(1) or draw()
    assert len(plots._KEPT) == 1
    if layout == "map":  # each of the three extents rendered once, then its background reused
        assert len(renders) == 2


def test_a_map_on_its_kept_background_equals_a_full_draw(tmp_path):
    """The map's data, title, frames and colour bar drawn on a restored background give the
    pixels a full draw of the same figure gives."""
    plots._KEPT.clear()
    FIGURES["map"][0](tmp_path / "first.png")  # leaves the background of the power maps' extent
    FIGURES["map"][2](tmp_path / "blit.png")  # drawn on it
    (fig, *axes), = plots._KEPT.values()
    for artist in fig.findobj(lambda a: a.get_animated()):
        artist.set_animated(False)
    fig.canvas.draw()
    full = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    assert np.array_equal(_pixels(tmp_path / "blit.png"), full)


def test_warm_up_writes_nothing_and_keeps_every_layout(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    plots._KEPT.clear()
    plots.warm_up()
    assert set(plots._KEPT) == set(FIGURES) and not list(tmp_path.iterdir())
    FIGURES["iop_apex"][0](tmp_path / "after.png")  # a warmed layout draws as a new one
    plots._KEPT.clear()
    FIGURES["iop_apex"][0](tmp_path / "new.png")
    assert np.array_equal(_pixels(tmp_path / "after.png"), _pixels(tmp_path / "new.png"))


def test_png_bytes_decode_to_the_image(tmp_path):
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)
    rgb[10:20] = 255  # flat rows, as in a figure
    path = tmp_path / "x.png"
    path.write_bytes(plots.png_bytes(rgb, "test"))
    with Image.open(path) as image:
        assert image.mode == "RGB" and image.info["Software"] == "test"
        assert np.array_equal(np.asarray(image), rgb)


def test_warm_up_stops_when_asked_before_each_layout(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    plots._KEPT.clear()
    asked = []

    def stop():
        asked.append(len(plots._KEPT))
        return len(plots._KEPT) == 1  # figures wait once one layout is warm

    plots.warm_up(stop)
    assert asked == [0, 1] and len(plots._KEPT) == 1
    plots.warm_up()  # later, the rest
    assert set(plots._KEPT) == set(FIGURES)


def _full_draw(fig) -> np.ndarray:
    """The kept Figure drawn whole, every artist included: what its blitted PNG must equal."""
    for artist in fig.findobj(lambda a: a.get_animated()):
        artist.set_animated(False)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def _count_full_draws(fig) -> list:
    renders = []
    fig.canvas.draw = lambda draw=fig.canvas.draw: renders.append(1) or draw()
    return renders


PREDICTED = [*STEPS[:-1], {**STEPS[-1], "apex_displacement_mm": 1.005 * STEPS[-1]["apex_displacement_mm"]}]
PREPARED = {  # a line plot's background rendered in advance (the last level's apex predicted), then the plot
    "iop_apex": (lambda: plots.prepare_iop_apex("ramp", [s["apex_displacement_mm"] for s in PREDICTED],
                                                [s["iop_mmHg"] for s in PREDICTED]),
                 FIGURES["iop_apex"][0]),
    "si_profile": (lambda: plots.prepare_si_profile(GRID), FIGURES["si_profile"][0]),
}


@pytest.mark.parametrize("layout", sorted(PREPARED))
def test_a_line_plot_on_its_prepared_background_equals_a_full_draw(layout, tmp_path):
    plots._KEPT.clear()
    prepare, plot = PREPARED[layout]
    prepare()
    (fig, *_), = plots._KEPT.values()
    renders = _count_full_draws(fig)
    plot(tmp_path / "blit.png")
    assert renders == []  # drawn on the background prepared
    assert np.array_equal(_pixels(tmp_path / "blit.png"), _full_draw(fig))


def test_the_iop_apex_limits_hold_the_data_and_are_the_same_for_nearby_data():
    for hi in (0.0123, 0.0871, 0.1654, 30.0):
        lo_lim, hi_lim = plots.rounded_limits(0.0, hi)
        assert lo_lim < 0.0 and hi * 1.03 < hi_lim < hi * 1.03 * plots.LIMIT_STEP
        same = [f for f in np.linspace(0.9, 1.1, 201) if plots.rounded_limits(0.0, f * hi) == (lo_lim, hi_lim)]
        assert 0.03 < max(same) - min(same) <= 0.04 + 1e-9  # (one step of rounding holds them)
    lo_lim, hi_lim = plots.rounded_limits(-0.02, 0.1)  # (an apex that sinks first)
    assert lo_lim < -0.02 and hi_lim > 0.1


def test_an_si_section_that_leaves_the_reference_limits_widens_them_at_equal_scale(tmp_path):
    plots._KEPT.clear()
    plots.prepare_si_profile(GRID)
    (fig, ax), = plots._KEPT.values()
    renders = _count_full_draws(fig)
    lifted = 40 * BULGE  # the apex ~2 mm up: out of the reference's frame
    plots.plot_si_profile(tmp_path / "si.png", GRID, lifted, 30.0)
    assert renders == [1]  # a frame of its own
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    for y, z in plots.si_section(GRID, lifted).values():
        assert x0 < y.min() and y.max() < x1 and y0 < z.min() and z.max() < y1
    width, height = ax.get_position().size * fig.get_size_inches()
    assert (y1 - y0) / (x1 - x0) == pytest.approx(height / width)  # equal scale on both axes
    assert np.array_equal(_pixels(tmp_path / "si.png"), _full_draw(fig))
