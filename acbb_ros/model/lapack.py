"""A 5x5 ``dgesv`` without importing scipy where scipy is not loaded yet.

``scipy.linalg`` costs ~0.3 s of imports (issue 11), more than the rest of an
``acbb sweep``. The solver's batch-of-one path calls :func:`dgesv` per Newton
step, so its cost per call matters too: scipy's LAPACK wrapper takes ~1 us,
numpy's gufunc ~2 us plus ~2 us for the error-state context it needs to keep
a singular matrix quiet. So the first call picks: scipy's ``dgesv`` if
``scipy.linalg`` is already imported, numpy's otherwise (the CLI, the replay
and the node: the diagnosis imports no scipy either; a few calls per cycle
solved on its own, none per batched one). Both call LAPACK's LU solve with
partial pivoting.
"""

import sys

import numpy as np

_dgesv = None


def _numpy_dgesv(a, b):
    """``(None, None, x, info)`` like LAPACK: info 1 (and x NaN) where ``a`` is singular."""
    from numpy.linalg import _umath_linalg

    # solve1 takes b as one right-hand side (a 2-D b would be solved row by row: the
    # transpose of LAPACK's answer for its columns), solve as columns.
    solve = _umath_linalg.solve1 if np.ndim(b) == 1 else _umath_linalg.solve
    with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
        x = solve(a, b)
    return None, None, x, 0 if np.isfinite(x).all() else 1


def dgesv(a, b):
    """Solve ``a x = b`` (5x5): ``(lu, piv, x, info)`` as ``scipy.linalg.lapack.dgesv``."""
    global _dgesv
    if _dgesv is None:
        if 'scipy.linalg' in sys.modules:
            from scipy.linalg.lapack import dgesv as lapack_dgesv

            _dgesv = lapack_dgesv
        else:
            _dgesv = _numpy_dgesv
    return _dgesv(a, b)
