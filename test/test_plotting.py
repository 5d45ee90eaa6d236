"""The figures' drawing helpers: min/max thinning of long lines, ticks with few artists."""

import numpy as np

from acbb_ros.model.plotting import envelope_points, light_axes, new_figure, save_figure, write_png


def test_envelope_points_keeps_every_bins_extremes():
    rng = np.random.default_rng(3)
    x = np.arange(1_200_000) / 20_000.0  # 60 s of 20 kHz samples
    y = np.sin(2 * np.pi * 3 * x) + rng.normal(scale=0.2, size=x.size)
    xs, ys = envelope_points(x, y, max_points=2000)
    assert len(xs) <= 2000
    assert np.all(np.diff(xs) > 0)  # the samples' own order
    # Each kept point is a sample, and each bin's min and max are among them.
    index = np.searchsorted(x, xs)
    assert np.array_equal(x[index], xs) and np.array_equal(y[index], ys)
    width = -(-x.size // 1000)
    for start in range(0, x.size, width * 97):  # every 97th bin
        chunk = y[start : start + width]
        assert chunk.min() in ys and chunk.max() in ys


def test_envelope_points_keeps_gaps_and_short_series():
    y = np.cos(np.arange(50_000) / 500.0)
    y[20_000:21_000] = np.nan  # a gap in the data: the line must still break there
    xs, ys = envelope_points(np.arange(y.size), y)
    assert np.isnan(ys).any()
    assert not np.isnan(ys[(xs < 20_000) | (xs >= 21_000)]).any()
    short = np.arange(10.0)
    xs, ys = envelope_points(short, 2 * short)  # short enough: every sample
    assert np.array_equal(xs, short) and np.array_equal(ys, 2 * short)


def _pixels(light):
    """A two-panel figure (shared x, an offset y formatter, a legend) drawn either way."""
    figure = new_figure(6, 4, dpi=90)
    top, bottom = figure.subplots(2, 1, sharex=True)
    t = np.linspace(0.0, 12.0, 400)
    top.plot(t, 1e6 + 1e-3 * np.sin(t), label='offset axis')
    top.legend(loc='best', fontsize=8)
    bottom.plot(t, 40 + 20 * np.cos(t))
    bottom.axvspan(2.0, 3.0, color='tab:red', alpha=0.12, lw=0)
    top.set_ylabel('a long label [unit]')
    bottom.set_ylabel('b [N]')
    bottom.set_xlabel('time [s]')
    if light:
        light_axes([top, bottom], grid_alpha=0.3, x_labels=[bottom])
    else:
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    figure.canvas.draw()
    return np.asarray(figure.canvas.buffer_rgba()).copy()


def test_light_axes_draws_the_same_pixels_as_matplotlibs_ticks():
    # Same locator, formatter, mark, text and label positions: the same picture (the
    # reports' sweep.png and envelope.png came out byte for byte the same, issue 11).
    ours, theirs = _pixels(light=True), _pixels(light=False)
    assert ours.shape == theirs.shape
    assert np.array_equal(ours, theirs)
    # The figure has ticks at all (a blank comparison would pass too).
    assert (ours[..., :3] < 100).sum() > 2000


def test_write_png_round_trips_the_canvas_pixels(tmp_path):
    from PIL import Image

    figure = new_figure(3, 2, dpi=90)
    ax = figure.subplots()
    ax.plot([0, 1, 2], [1, 0, 2], color='tab:red')
    figure.canvas.draw()
    pixels = np.asarray(figure.canvas.buffer_rgba()).copy()
    save_figure(figure, tmp_path / 'a.png')
    with Image.open(tmp_path / 'a.png') as image:
        assert image.mode == 'RGB'  # opaque: no alpha channel written
        # PIL reads the resolution back from pixels per metre, to ~1e-3 dpi.
        assert np.allclose(image.info['dpi'], (90, 90), atol=0.01)
        assert np.array_equal(np.asarray(image), pixels[:, :, :3])
    # A see-through background keeps its alpha.
    see_through = pixels.copy()
    see_through[:10, :, 3] = 0
    write_png(tmp_path / 'b.png', see_through, 90)
    with Image.open(tmp_path / 'b.png') as image:
        assert image.mode == 'RGBA'
        assert np.array_equal(np.asarray(image), see_through)
    assert (pixels[:, :, :3] < 100).any()  # something was drawn
