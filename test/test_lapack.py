"""The solver's 5x5 dgesv: numpy's path (CLI, scipy not loaded) against scipy's LAPACK."""

import numpy as np
from scipy.linalg.lapack import dgesv as scipy_dgesv

from acbb_ros.model import lapack


def test_numpy_path_solves_like_lapack():
    rng = np.random.default_rng(11)
    for _ in range(50):
        a = rng.normal(size=(5, 5)) + 3 * np.eye(5)
        b = rng.normal(size=5)
        _, _, x, info = lapack._numpy_dgesv(a, b)
        _, _, expected, expected_info = scipy_dgesv(a, b)
        assert info == expected_info == 0
        # The same LU with partial pivoting; 1e-12 relative leaves room for a
        # different BLAS build of the two wheels (same one here: equal bits).
        np.testing.assert_allclose(x, expected, rtol=1e-12, atol=1e-14)


def test_numpy_path_solves_columns_like_lapack():
    # A 2-D right-hand side is columns (the solver inverts a matrix with b = I).
    rng = np.random.default_rng(12)
    a = rng.normal(size=(5, 5)) + 3 * np.eye(5)
    for b in (np.eye(5), rng.normal(size=(5, 3))):
        _, _, x, info = lapack._numpy_dgesv(a, b)
        _, _, expected, expected_info = scipy_dgesv(a, b)
        assert info == expected_info == 0
        np.testing.assert_allclose(x, expected, rtol=1e-12, atol=1e-14)  # as above


def test_numpy_path_reports_a_singular_matrix_quietly(recwarn):
    a = np.ones((5, 5))  # rank 1
    _, _, x, info = lapack._numpy_dgesv(a, np.arange(5.0))
    assert info != 0
    assert not np.isfinite(x).all()
    assert len(recwarn) == 0


def test_first_call_picks_scipy_when_it_is_loaded(monkeypatch):
    # In this process scipy.linalg is imported (above): the replay's case.
    monkeypatch.setattr(lapack, '_dgesv', None)
    lapack.dgesv(np.eye(5), np.ones(5))
    assert lapack._dgesv is scipy_dgesv
