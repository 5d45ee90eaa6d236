"""The diagnosis' numpy versions of scipy routines against scipy itself (issue 11).

acbb_ros.diagnosis.numerics replaces scipy.signal (butter, sosfiltfilt),
scipy.optimize.brentq, scipy.linalg.solve_toeplitz, scipy.interpolate.CubicSpline
and scipy.fft.next_fast_len so that the diagnosis imports no scipy. Each is
compared here with scipy's own function on generated inputs, including the
edge cases (short signals, signals shorter than the filter's response, points
outside the spline's range, brackets without a sign change).
"""

import math

import numpy as np
import pytest
import scipy.fft
from scipy import interpolate, linalg, optimize
from scipy import signal as sps

from acbb_ros.diagnosis import numerics
from acbb_ros.diagnosis.fault import BANDPASS_ORDER

#: Round-off: the same sums in another order, or through an FFT instead of a
#: recursion, agree to ~1e-16 x log2(n) of the largest magnitude; 1e-12 leaves
#: margin while a wrong design, padding or initial state differs by 1e-3 or more.
ROUND_OFF = 1e-12

#: Filters whose corner is below 1 % of the sample rate (poles within ~1e-3 of z = 1;
#: narrower than any band the diagnosis chooses) round off more in either method: against
#: an 80-bit (long double) run of the recursion, scipy's output and this FFT version both
#: differ by ~1e-12 of the input's magnitude there, so they may differ by 1e-10 from each other.
NARROW_ROUND_OFF = 1e-10
#: (sample rate [Hz], kind, band [Hz]): the rig's and MFPT's rates, the diagnosis'
#: low-, high- and band-passes (kurtogram bands, 'wide' bands), narrow ones and ones
#: near DC and fs/2, whose responses are long.
DESIGNS = [
    (20000.0, 'lowpass', 2500.0),
    (20000.0, 'highpass', 300.0),
    (20000.0, 'bandpass', (2500.0, 5000.0)),
    (20000.0, 'bandpass', (9500.0, 9990.0)),
    (20000.0, 'bandpass', (100.0, 300.0)),
    (97656.0, 'highpass', 1000.0),
    (97656.0, 'bandpass', (12207.0, 24414.0)),
    (48828.0, 'lowpass', 50.0),
    (12800.0, 'bandpass', (10.0, 60.0)),
]


def test_next_fast_len_is_scipys():
    targets = [*range(1, 3000), 10007, 19999, 20000, 65537, 97657, 123456789]
    for target in targets:
        for real in (False, True):
            assert numerics.next_fast_len(target, real) == scipy.fft.next_fast_len(target, real)


@pytest.mark.parametrize(('fs', 'kind', 'band'), DESIGNS)
def test_the_butterworth_design_is_scipys(fs, kind, band):
    expected = sps.butter(BANDPASS_ORDER, band, btype=kind, fs=fs, output='sos')
    actual = numerics.butterworth_sos(BANDPASS_ORDER, band, fs, kind)
    # The same operations in the same order: equal up to a few ulps (in practice bit for bit).
    np.testing.assert_allclose(actual, expected, rtol=1e-14, atol=0)


def test_the_butterworth_design_rejects_what_it_cannot_design():
    with pytest.raises(ValueError, match='order'):
        numerics.butterworth_sos(3, 100.0, 1000.0, 'lowpass')
    with pytest.raises(ValueError, match='band'):
        numerics.butterworth_sos(4, 600.0, 1000.0, 'lowpass')
    with pytest.raises(ValueError, match='kind'):
        numerics.butterworth_sos(4, 100.0, 1000.0, 'bandstop')


def _signals(n, rng):
    t = np.arange(n)
    yield rng.normal(size=n) + 3.0  # noise on an offset: the padding's and zi's job
    yield np.where(t > n // 3, 1.0, -2.0) + 0.1 * rng.normal(size=n)  # a step
    yield np.sin(0.05 * t) * np.exp(-t / n) + 1e3  # large offset, small signal


@pytest.mark.parametrize(('fs', 'kind', 'band'), DESIGNS)
def test_the_zero_phase_filter_is_scipys_sosfiltfilt(fs, kind, band):
    sections = sps.butter(BANDPASS_ORDER, band, btype=kind, fs=fs, output='sos')
    zero_phase = numerics.ZeroPhaseFilter(sections)
    narrow = min(np.atleast_1d(band)) / fs
    rng = np.random.default_rng(3)
    # Long and short windows, one just longer than the padding, one shorter than the
    # response, then the first length again (its responses are kept per FFT length).
    lengths = [20000, 4097, zero_phase.padding + 1, zero_phase.response_length // 2 + 40, 20000]
    for n in lengths:
        for x in _signals(n, rng):
            expected = sps.sosfiltfilt(sections, x)
            actual = zero_phase(x)
            assert actual.shape == expected.shape
            error = np.max(np.abs(actual - expected)) / np.max(np.abs(x))
            assert error <= (ROUND_OFF if narrow > 0.01 else NARROW_ROUND_OFF), (n, kind)


def test_the_response_length_bounds_the_responses_tails():
    # The sums of |h| and |f| beyond the length (measured by the recursion, which has no
    # FFT round-off floor) must be below RESPONSE_TAIL, and not by orders of magnitude
    # more than needed (a loose bound costs FFT length): the tail from L / 2 is not.
    for fs, kind, band in DESIGNS:
        sections = sps.butter(BANDPASS_ORDER, band, btype=kind, fs=fs, output='sos')
        length = numerics.ZeroPhaseFilter(sections).response_length
        impulse = np.zeros(2 * length)
        impulse[0] = 1.0
        h = sps.sosfilt(sections, impulse)
        f, _ = sps.sosfilt(sections, np.zeros(2 * length), zi=sps.sosfilt_zi(sections))
        for response in (h, f):
            assert np.abs(response[length:]).sum() <= numerics.RESPONSE_TAIL, band
        assert np.abs(h[length // 2 :]).sum() > numerics.RESPONSE_TAIL / 1e6, band


def test_the_zero_phase_filter_rejects_a_signal_no_longer_than_its_padding():
    sections = sps.butter(BANDPASS_ORDER, 1000.0, fs=20000.0, output='sos')
    zero_phase = numerics.ZeroPhaseFilter(sections)
    with pytest.raises(ValueError, match='padding'):
        zero_phase(np.ones(zero_phase.padding))
    with pytest.raises(ValueError, match='padlen'):
        sps.sosfiltfilt(sections, np.ones(zero_phase.padding))  # scipy refuses it too


def test_sosfilt_zi_is_scipys():
    for fs, kind, band in DESIGNS:
        sections = sps.butter(BANDPASS_ORDER, band, btype=kind, fs=fs, output='sos')
        # A 2x2 solve by hand against LAPACK's LU: round-off of the state's magnitude.
        np.testing.assert_allclose(
            numerics.sosfilt_zi(sections), sps.sosfilt_zi(sections), rtol=1e-10, atol=1e-13
        )


FUNCTIONS = [
    (lambda x: x**3 - 2 * x - 5, 2.0, 3.0),
    (lambda x: math.cos(x) - x, 0.0, 1.0),
    (lambda x: math.exp(x) - 1e3, 0.0, 10.0),
    (lambda x: (x - 0.3) ** 3, 0.0, 1.0),  # flat at the root: bisection steps
    (lambda x: math.atan(1e4 * (x - 0.123456789)), -5.0, 5.0),  # steep
    (lambda x: x - 0.5, 0.5, 1.0),  # root at the bracket's end
]


@pytest.mark.parametrize(('function', 'a', 'b'), FUNCTIONS)
@pytest.mark.parametrize('xtol', [1e-9, 2e-12])
def test_brentq_takes_scipys_steps(function, a, b, xtol):
    expected, result = optimize.brentq(function, a, b, xtol=xtol, full_output=True)
    calls = []

    def counted(x):
        calls.append(x)
        return function(x)

    # The same iteration in the same floating-point operations: the same root, bit for bit,
    # after the same number of function evaluations.
    assert numerics.brentq(counted, a, b, xtol=xtol) == expected
    assert len(calls) == result.function_calls


def test_brentq_refuses_what_scipy_refuses():
    with pytest.raises(ValueError, match='different signs'):
        numerics.brentq(lambda x: x * x + 1, -1.0, 1.0)
    with pytest.raises(ValueError, match='NaN'):
        numerics.brentq(lambda x: math.nan, -1.0, 1.0)
    with pytest.raises(RuntimeError, match='converge'):
        numerics.brentq(lambda x: (x - 0.3) ** 3, 0.0, 1.0, maxiter=2)


def _autocorrelation(x, lags):
    x = x - x.mean()
    return np.array([np.dot(x[: len(x) - k], x[k:]) for k in range(lags + 1)])


@pytest.mark.parametrize('order', [1, 2, 8, 32])
def test_the_yule_walker_solve_is_scipys_solve_toeplitz(order):
    rng = np.random.default_rng(order)
    noise = rng.normal(size=20000)
    broadband = sps.lfilter([1.0], [1.0, -0.6, 0.2], noise)  # an AR(2) process
    band_limited = sps.sosfiltfilt(sps.butter(4, [0.2, 0.3], 'bandpass', output='sos'), noise)
    for x, tolerance in ((broadband, 1e-12), (band_limited, 1e-6)):
        r = _autocorrelation(x, order)
        r[0] *= 1 + 1e-9  # the diagnosis' diagonal loading (fault.SIZE_AR_LOADING)
        expected = linalg.solve_toeplitz(r[:order], r[1 : order + 1])
        actual = numerics.solve_yule_walker(r)
        # Round-off grows with the Toeplitz matrix's condition number: ~1e2 for the AR(2)
        # process, up to ~1e9 (the loading's bound) for the band-limited one, where two
        # exact algorithms differ by ~1e-16 x cond relative.
        scale = np.max(np.abs(expected))
        assert np.max(np.abs(actual - expected)) <= tolerance * scale, order


def test_the_yule_walker_solve_refuses_a_singular_system_as_scipy_does():
    with pytest.raises(np.linalg.LinAlgError):
        numerics.solve_yule_walker([1.0, 1.0, 1.0])
    with pytest.raises(np.linalg.LinAlgError):
        linalg.solve_toeplitz([1.0, 1.0], [1.0, 1.0])


def _shaft_grid(n, rng):
    """Increasing, unevenly spaced abscissae like order tracking's (speed +-30 %)."""
    speed = 1.0 + 0.3 * np.sin(np.linspace(0, 6, n)) + 0.05 * rng.random(n)
    return np.concatenate(([0.0], np.cumsum(speed[1:] + speed[:-1]) / 2))


@pytest.mark.parametrize('n', [2, 3, 4, 5, 6, 7, 100, 20001])
def test_the_spline_is_scipys_not_a_knot_cubic_spline(n):
    rng = np.random.default_rng(n)
    x = _shaft_grid(n, rng)
    y = np.sin(x) + 0.1 * rng.normal(size=n)
    span = x[-1] - x[0]
    # Inside (a dense grid, the knots themselves, both ends) and outside (NaN) the range.
    points = np.concatenate(
        (np.linspace(x[0], x[-1], 3 * n + 7), x, [x[0] - 1e-9, x[-1] + 1e-9, x[0] - span])
    )
    expected = interpolate.CubicSpline(x, y, extrapolate=False)(points)
    actual = numerics.CubicSpline(x, y)(points)
    np.testing.assert_array_equal(np.isnan(actual), np.isnan(expected))
    inside = ~np.isnan(expected)
    # Cyclic reduction against LAPACK's banded LU on a diagonally dominant system:
    # round-off of the values' magnitude.
    assert np.max(np.abs(actual[inside] - expected[inside])) <= ROUND_OFF * np.max(np.abs(y))


def test_the_spline_refuses_what_it_cannot_fit():
    with pytest.raises(ValueError, match='increasing'):
        numerics.CubicSpline([0.0, 1.0, 1.0, 2.0], [0.0, 1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match='length'):
        numerics.CubicSpline([0.0], [1.0])
