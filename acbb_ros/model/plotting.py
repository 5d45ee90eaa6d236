"""Paper-style figures of a sweep: contact angles, contact forces, diagonal stiffness.

matplotlib is imported here only, inside the functions that draw (its import
costs ~0.4 s, issue 11), and never ``matplotlib.pyplot``: a figure is drawn on
an Agg canvas of its own (no display, no global figure list), and pyplot's
import alone reads every bundled style sheet (~0.05-0.1 s).
"""

from pathlib import Path

import numpy as np

#: Points a line of the reports keeps at most; a longer series is drawn from
#: its min/max envelope over ENVELOPE_POINTS / 2 bins, which looks the same at
#: the reports' widths (<= 1540 px: a bin is under a pixel wide) and keeps
#: every extreme.
ENVELOPE_POINTS = 2000
#: Resolution of the sweep figure [dots per inch]: 1540 x 1100 px for 14 x 10 in.
SWEEP_DPI = 110


def new_figure(width_in, height_in, dpi=100):
    """Return a matplotlib ``Figure`` on its own Agg canvas (no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=dpi)
    FigureCanvasAgg(figure)
    return figure


def envelope_points(x, y, max_points=ENVELOPE_POINTS):
    """Return ``(x, y)`` thinned to at most ``max_points`` with every bin's min and max kept.

    The series is cut into at most ``max_points // 2`` bins of consecutive
    samples; each bin gives its smallest and its largest value, in the order
    they occur, at their own ``x`` (plus its first NaN, so that a gap still
    breaks the line; then a bin may give 3 points). Drawn as a line, that is
    the same picture as every sample when a bin is narrower than a pixel. A
    series of at most ``max_points`` samples is returned as it is.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(y)
    if n <= max_points:
        return x, y
    width = -(-n // max(max_points // 2, 1))  # samples per bin, rounded up
    bins = -(-n // width)
    padded = np.full(bins * width, np.nan)
    padded[:n] = y
    rows = padded.reshape(bins, width)
    gaps = np.isnan(rows)
    gaps[-1, n - (bins - 1) * width :] = False  # the padding is no gap
    offsets = np.arange(bins) * width
    picks = [
        offsets + np.argmin(np.where(gaps | np.isnan(rows), np.inf, rows), axis=1),
        offsets + np.argmax(np.where(gaps | np.isnan(rows), -np.inf, rows), axis=1),
    ]
    has_gap = gaps.any(axis=1)
    if has_gap.any():
        picks.append((offsets + np.argmax(gaps, axis=1))[has_gap])
    index = np.unique(np.minimum(np.concatenate(picks), n - 1))  # sorted: the samples' order
    return x[index], y[index]


#: Tick marks and their labels as matplotlib's defaults draw them: tick length and
#: label pad [pt] (rc xtick.major.size, .pad), tick width [pt], axis-label pad [pt]
#: (rc axes.labelpad), grid colour and width (rc grid.color, grid.linewidth).
TICK_SIZE_PT = 3.5
TICK_PAD_PT = 3.5
TICK_WIDTH_PT = 0.8
LABEL_PAD_PT = 4.0
GRID_COLOUR = '#b0b0b0'
GRID_WIDTH_PT = 0.8
#: Relative slack with which a tick at the edge of the view still counts as inside
#: (matplotlib keeps such ticks too).
TICK_EDGE_TOLERANCE = 1e-9


def light_axes(axes, grid_alpha=None, x_labels=None):
    """Draw the major ticks, tick labels and grid of ``axes`` with a few artists instead of many.

    matplotlib makes five artists per tick (two marks, a grid line, two
    labels): for the reports' 13 panels that was most of the drawing time
    (issue 11). Here each panel's own locator and formatter give the same
    ticks and texts, but all marks of an axis are one line of markers, its
    grid one collection and each label one text; the axis labels go where
    matplotlib puts them (past the widest tick label, ``axes.labelpad``).
    Call it last, once the panels' data and limits are final: it fixes the
    ticks of the limits it sees. ``axes``: panels (shared axes too); x tick
    labels only on those in ``x_labels`` (default: all), e.g. the lowest of a
    shared x axis. A formatter's offset (``1e6``, ``+2e3``) is still drawn by
    matplotlib (a formatter without labels keeps it: with no ticks left,
    matplotlib's own formatter would say none); on an x axis it then sits next
    to the tick labels rather than under them (no report's x axis has one).
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.markers import TICKDOWN, TICKLEFT
    from matplotlib.ticker import FixedFormatter, NullLocator
    from matplotlib.transforms import ScaledTranslation

    axes = list(axes)
    x_labels = axes if x_labels is None else list(x_labels)
    # Every tick first: shared axes share their locator, which is then replaced.
    plans = []
    for ax in axes:
        for name, axis in (('x', ax.xaxis), ('y', ax.yaxis)):
            low, high = sorted(axis.get_view_interval())
            every = list(axis.get_major_locator()())
            formatter = axis.get_major_formatter()
            texts = formatter.format_ticks(every)  # as a set, as matplotlib formats them
            offset = formatter.get_offset()  # what format_ticks found for the whole set
            slack = TICK_EDGE_TOLERANCE * (high - low)
            kept = [
                (v, t)
                for v, t in zip(every, texts, strict=True)
                if low - slack <= v <= high + slack
            ]
            plans.append((ax, name, axis, kept, offset))
    for ax, name, axis, kept, offset in plans:
        axis.set_major_locator(NullLocator())
        keeper = FixedFormatter([])  # no labels of its own, the offset text only
        keeper.set_offset_string(offset)
        axis.set_major_formatter(keeper)
        figure = ax.figure
        inches = figure.dpi_scale_trans
        along = ax.get_xaxis_transform() if name == 'x' else ax.get_yaxis_transform()
        locs = [v for v, _ in kept]
        zeros = [0.0] * len(locs)
        ax.add_line(
            Line2D(
                *((locs, zeros) if name == 'x' else (zeros, locs)),
                transform=along,
                marker=TICKDOWN if name == 'x' else TICKLEFT,
                linestyle='none',
                markersize=TICK_SIZE_PT,
                markeredgewidth=TICK_WIDTH_PT,
                color='black',
                clip_on=False,
            )
        )
        if grid_alpha is not None and locs:
            ax.add_collection(
                LineCollection(
                    [((v, 0), (v, 1)) if name == 'x' else ((0, v), (1, v)) for v in locs],
                    transform=along,
                    colors=GRID_COLOUR,
                    linewidths=GRID_WIDTH_PT,
                    alpha=grid_alpha,
                    zorder=1.5,  # under the lines, as axes.axisbelow 'line' puts the grid
                ),
                autolim=False,
            )
        if name == 'x' and ax not in x_labels:
            continue
        pad = (TICK_SIZE_PT + TICK_PAD_PT) / 72  # [in]
        shift = (
            ScaledTranslation(0, -pad, inches)
            if name == 'x'
            else ScaledTranslation(-pad, 0, inches)
        )
        labels = [
            ax.text(
                *((v, 0) if name == 'x' else (0, v)),
                text,
                transform=along + shift,
                ha='center' if name == 'x' else 'right',
                va='top' if name == 'x' else 'center_baseline',
                fontsize='medium',
                clip_on=False,
            )
            for v, text in kept
        ]
        renderer = figure.canvas.get_renderer()
        boxes = [label.get_window_extent(renderer) for label in labels]
        room = max((b.height if name == 'x' else b.width for b in boxes), default=0.0) / figure.dpi
        gap = pad + room + LABEL_PAD_PT / 72  # [in]
        if name == 'x':
            axis.set_label_coords(0.5, 0, ax.transAxes + ScaledTranslation(0, -gap, inches))
        else:
            axis.set_label_coords(0, 0.5, ax.transAxes + ScaledTranslation(-gap, 0, inches))


#: zlib level of the figures' PNGs: 1, the fastest that compresses. A plot is
#: mostly runs of one colour, so level 1 gives files ~10 % larger than level 6
#: (PIL's default) in a fraction of the time (issue 11).
PNG_LEVEL = 1
#: Inches per metre: a PNG states its resolution in pixels per metre (pHYs).
METRES_PER_INCH = 0.0254


def save_figure(figure, path, png_level=PNG_LEVEL):
    """Draw ``figure`` at its own dpi into ``path`` (PNG, or the type its suffix names).

    A PNG is written by :func:`write_png` from the canvas' pixels.
    """
    if Path(path).suffix.lower() != '.png':
        figure.savefig(path, dpi=figure.dpi)
        return path
    canvas = figure.canvas
    canvas.draw()
    write_png(path, np.asarray(canvas.buffer_rgba()), figure.dpi, png_level)
    return path


def write_png(path, rgba, dpi, level=PNG_LEVEL):
    """Write ``rgba`` ((height, width, 4) uint8) as a PNG of ``dpi`` dots per inch.

    RGB when every pixel is opaque (a figure on its white background: the same
    pixels in three quarters of the bytes), RGBA otherwise. The rows go
    unfiltered to zlib: PIL's PNG encoder (via ``savefig``) took twice as long
    at the same zlib level (the report's three PNGs: ~75 against ~40 ms CPU)
    for files of about the same size (-8 to +8 %).
    """
    import zlib

    height, width, _ = rgba.shape
    opaque = bool((rgba[:, :, 3] == 255).all())
    channels = 3 if opaque else 4
    rows = np.zeros((height, 1 + width * channels), np.uint8)  # a 0 byte per row: no filter
    # One copy: the rows' pixel bytes seen as (height, width, channels) (a view: only the
    # contiguous last axis is split).
    rows[:, 1:].reshape(height, width, channels)[...] = rgba[:, :, :channels]

    def chunk(kind, data):
        body = kind + data
        return len(data).to_bytes(4, 'big') + body + zlib.crc32(body).to_bytes(4, 'big')

    header = (
        width.to_bytes(4, 'big')
        + height.to_bytes(4, 'big')
        # 8 bits per channel, truecolour (2) or with alpha (6); deflate, no filters, no interlace
        + bytes([8, 2 if opaque else 6, 0, 0, 0])
    )
    per_metre = round(dpi / METRES_PER_INCH).to_bytes(4, 'big')
    Path(path).write_bytes(
        b'\x89PNG\r\n\x1a\n'
        + chunk(b'IHDR', header)
        + chunk(b'pHYs', per_metre + per_metre + b'\x01')  # unit 1: the metre
        + chunk(b'tEXt', b'Software\x00acbb_ros (matplotlib Agg)')
        + chunk(b'IDAT', zlib.compress(rows.tobytes(), level))
        + chunk(b'IEND', b'')
    )


#: ``Figure.subplots_adjust`` margins of the 3x3 sweep figure (14 x 10 in):
#: room for the y labels left of each panel, and for the x labels below the
#: lowest row only (all panels share the x axis).
SWEEP_MARGINS = {
    'left': 0.055,
    'right': 0.99,
    'bottom': 0.05,
    'top': 0.955,
    'wspace': 0.25,
    'hspace': 0.08,
}


def plot_sweep(sweep, path, ball=3, title=None):
    """Write a PNG with the time-varying curves of ``ball`` (1-based) and the stiffness.

    The shaded spans are the times when that ball (angle and force panels) or
    any ball (stiffness panels) sits over the defect, h > 0.
    """
    index = ball - 1
    use_time = np.all(np.isfinite(sweep.time))
    x = sweep.time * 1e3 if use_time else np.degrees(sweep.cage_angle)
    xlabel = 'time t [ms]' if use_time else 'cage angle [deg]'
    ok = sweep.converged
    in_defect_ball = sweep.defect_drop[:, index] > 0
    in_defect_any = (sweep.defect_drop > 0).any(axis=1)
    diagonal = np.diagonal(sweep.stiffness, axis1=1, axis2=2)

    # Fixed margins, not constrained layout: that measures every text of the
    # figure to place the axes and cost more than drawing them (issue 11).
    # One x axis for all panels (the same times): its tick labels and label are
    # drawn under the lowest row only, a third of the texts (text is most of the
    # drawing time, issue 11).
    fig = new_figure(14, 10, dpi=SWEEP_DPI)
    axes = fig.subplots(3, 3, sharex=True)
    fig.subplots_adjust(**SWEEP_MARGINS)
    panels = [
        (
            axes[0, 0],
            np.degrees(sweep.contact_angle_inner[:, index]),
            f'ball {ball} inner contact angle [deg]',
            in_defect_ball,
        ),
        (
            axes[0, 1],
            np.degrees(sweep.contact_angle_outer[:, index]),
            f'ball {ball} outer contact angle [deg]',
            in_defect_ball,
        ),
        (
            axes[0, 2],
            sweep.defect_drop[:, index] * 1e6,
            f'ball {ball} defect drop h [um]',
            in_defect_ball,
        ),
        (
            axes[1, 0],
            sweep.force_inner[:, index],
            f'ball {ball} inner contact force [N]',
            in_defect_ball,
        ),
        (
            axes[1, 1],
            sweep.force_outer[:, index],
            f'ball {ball} outer contact force [N]',
            in_defect_ball,
        ),
        (axes[1, 2], diagonal[:, 0] / 1e6, 'Kxx [N/um]', in_defect_any),
        (axes[2, 0], diagonal[:, 1] / 1e6, 'Kyy [N/um]', in_defect_any),
        (axes[2, 1], diagonal[:, 2] / 1e6, 'Kzz [N/um]', in_defect_any),
        (axes[2, 2], None, None, in_defect_any),
    ]
    for ax, values, label, zone in panels:
        _shade(ax, x, zone)
        if values is None:
            ax.plot(x[ok], diagonal[ok, 3] / 1e3, label='K theta_x theta_x')
            ax.plot(x[ok], diagonal[ok, 4] / 1e3, label='K theta_y theta_y')
            ax.set_ylabel('angular stiffness [N m/mrad]')
            ax.legend(loc='best', fontsize=8)
        else:
            ax.plot(x[ok], values[ok])
            ax.set_ylabel(label)
        if (~ok).any():
            ax.plot(x[~ok], np.zeros((~ok).sum()), 'rx', label='not converged')
    for ax in axes[-1]:
        ax.set_xlabel(xlabel)
    light_axes(axes.flat, grid_alpha=0.3, x_labels=axes[-1])
    load = sweep.load
    fig.suptitle(
        title
        or (
            f'speed {abs(sweep.speed) * 60 / (2 * np.pi):.0f} rpm, Fx {load.fx:g} N, '
            f'Fy {load.fy:g} N, Fz {load.fz:g} N, Mx {load.mx:g} N m, My {load.my:g} N m; '
            'shaded: over the defect'
        )
    )
    return save_figure(fig, path)


def _shade(ax, x, mask):
    if not mask.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(x[start], x[min(stop, len(x)) - 1], color='tab:red', alpha=0.12, lw=0)
