"""Paper-style figures of a sweep: contact angles, contact forces, diagonal stiffness.

matplotlib is imported here only, with the non-interactive Agg backend, so the
model never needs a display.
"""

import numpy as np

#: ``Figure.subplots_adjust`` margins of the 3x3 sweep figure (14 x 10 in):
#: room for the y labels left of each panel and the x labels below it.
SWEEP_MARGINS = {
    'left': 0.055,
    'right': 0.99,
    'bottom': 0.05,
    'top': 0.955,
    'wspace': 0.25,
    'hspace': 0.25,
}


def plot_sweep(sweep, path, ball=3, title=None, pil_kwargs=None):
    """Write a PNG with the time-varying curves of ``ball`` (1-based) and the stiffness.

    The shaded spans are the times when that ball (angle and force panels) or
    any ball (stiffness panels) sits over the defect, h > 0. ``pil_kwargs``
    (PNG only) goes to ``savefig``, e.g. a zlib level.
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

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
    fig, axes = plt.subplots(3, 3, figsize=(14, 10))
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
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    load = sweep.load
    fig.suptitle(
        title
        or (
            f'speed {abs(sweep.speed) * 60 / (2 * np.pi):.0f} rpm, Fx {load.fx:g} N, '
            f'Fy {load.fy:g} N, Fz {load.fz:g} N, Mx {load.mx:g} N m, My {load.my:g} N m; '
            'shaded: over the defect'
        )
    )
    fig.savefig(path, dpi=110, **({'pil_kwargs': pil_kwargs} if pil_kwargs else {}))
    plt.close(fig)
    return path


def _shade(ax, x, mask):
    if not mask.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(x[start], x[min(stop, len(x)) - 1], color='tab:red', alpha=0.12, lw=0)
