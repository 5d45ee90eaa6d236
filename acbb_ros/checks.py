"""Checks of numbers and arrays shared by every layer (configuration, signals, topic values)."""

import numpy as np


def per_sample_speed(speed, n, name):
    """Return a shaft speed [rad/s] given as one number or one per sample, as an (n,) float array.

    Raises ValueError naming ``name`` for a wrong shape or a non-finite value.
    """
    values = np.asarray(speed, dtype=float)
    if values.ndim == 0:
        values = np.full(n, float(values))
    if values.shape != (n,):
        raise ValueError(
            f'{name}: must be a number or have shape ({n},), got shape {values.shape}'
        )
    if not np.all(np.isfinite(values)):
        raise ValueError(f'{name}: must be finite')
    return values
