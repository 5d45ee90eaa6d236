"""LAPACK's ``dgesv`` from scipy, imported on the first call.

``scipy.linalg`` costs ~0.3 s of imports (issue 11), and the paths that solve
batches (``acbb sweep``) never need it: numpy solves those. Only the solver's
batch-of-one path calls :func:`dgesv`, and pays for the import then, once.
"""

_dgesv = None


def dgesv(a, b):
    """``scipy.linalg.lapack.dgesv(a, b)``: ``(lu, piv, x, info)``."""
    global _dgesv
    if _dgesv is None:
        from scipy.linalg.lapack import dgesv as lapack_dgesv

        _dgesv = lapack_dgesv
    return _dgesv(a, b)
