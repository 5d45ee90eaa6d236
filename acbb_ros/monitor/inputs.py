"""Plausibility checks of live inputs, free of ROS so the node and replay share them.

Each check returns None for a good value or a short reason for a bad one; the
caller counts, logs and reports the reason. Limits are passed in (they are
node parameters), never global.
"""

import math
from dataclasses import dataclass

import numpy as np

from acbb_ros.units import RPM


@dataclass(frozen=True)
class InputLimits:
    """What counts as absurd. Defaults fit industrial spindles and test rigs."""

    max_speed: float = 20000 * RPM  #: [rad/s]
    max_force: float = 1e6  #: per component [N]
    max_moment: float = 1e4  #: per component [N m]
    max_acceleration: float = 1e5  #: per sample [m/s^2] (10^4 g: beyond any accelerometer)
    max_block_samples: int = 1_000_000  #: per vibration message


def speed_problem(speed, limits):
    if not math.isfinite(speed):
        return f'speed is not finite ({speed})'
    if abs(speed) > limits.max_speed:
        return f'|speed| {abs(speed):.1f} rad/s exceeds the limit {limits.max_speed:.1f} rad/s'
    return None


def load_problem(force, moment, limits):
    """Check a wrench (force [N], moment [N m], 3-vectors): finite, not absurd, some thrust.

    Whether a thrust can hold a given radial load and moment is left to the
    solver: an equilibrium that exists but puts balls over the groove shoulder
    is caught by :func:`solution_problem`, one that does not exist does not
    converge; both are reported, neither is published.
    """
    values = list(force) + list(moment)
    if not all(math.isfinite(v) for v in values):
        return 'load has a non-finite component'
    if max(abs(v) for v in force) > limits.max_force:
        return f'a force component exceeds {limits.max_force:g} N'
    if max(abs(v) for v in moment) > limits.max_moment:
        return f'a moment component exceeds {limits.max_moment:g} N m'
    if force[2] <= 0:
        return f'thrust Fz = {force[2]:g} N: an angular-contact bearing needs positive thrust'
    return None


def vibration_problem(samples, declared_size, limits):
    """Check a vibration block: ``samples`` as received.

    ``declared_size`` is the size from the layout (None if no layout).
    """
    n = len(samples)
    if n == 0:
        return 'empty vibration block'
    if n > limits.max_block_samples:
        return f'vibration block of {n} samples exceeds {limits.max_block_samples}'
    if declared_size is not None and declared_size != n:
        return f'layout says {declared_size} samples but the block has {n}'
    values = np.asarray(samples, dtype=float)
    if not np.isfinite(values).all():
        return 'vibration block has non-finite samples'
    if np.abs(values).max() > limits.max_acceleration:
        return f'vibration sample beyond {limits.max_acceleration:g} m/s^2'
    return None


def solution_problem(solution):
    """Why a converged solution is outside what the model describes, or None.

    The groove of the model is a full circle, so under an extreme moment or a
    radial load with too little thrust a ball can find an equilibrium on the
    far side of the groove (contact angle <= 0) or past its bottom: a real
    angular-contact bearing has a shoulder there, so such a state is not a
    prediction. Only balls in contact with the inner ring count: a ball whose
    inner contact has opened is held against the outer race by its centrifugal
    force alone, at an outer angle of about zero (docs/model.md §4), which is fine.
    """
    loaded = solution.force_inner > 0
    for name in ('contact_angle_inner', 'contact_angle_outer'):
        angles = getattr(solution, name)[loaded]
        if angles.size and (angles.min() <= 0 or angles.max() >= np.pi / 2):
            worst = angles.min() if angles.min() <= 0 else angles.max()
            return (
                f'{name} {np.degrees(worst):.1f} deg outside (0, 90): '
                'the ball is over the groove shoulder '
                '(thrust too small for the radial load or moment?)'
            )
    return None
