"""
The diagnosis' cached designs and shared intermediate results give what computing afresh gives.

acbb_ros.diagnosis.fault keeps Butterworth designs per (sample rate, band) and Hann
windows per length, takes the kurtogram's spectrum and level-0 Hilbert transform on into the
envelope, computes only the kurtogram levels that can be chosen, and batches the
size estimate's jackknife; acbb_ros.diagnosis.hypotheses does its +-1 bin maximum
and line dilation in numpy. Each is compared here with the direct computation (scipy's
own function where there is one) on generated signals, including a change of sample
rate or length between calls, so that a cache keyed on too little fails.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy import ndimage
from scipy import signal as sps

from acbb_ros.cli.main import load_model
from acbb_ros.diagnosis import fault
from acbb_ros.diagnosis import hypotheses
from acbb_ros.diagnosis import numerics
from acbb_ros.diagnosis.fault import (
    PassageTimeModel,
    amplitude_spectrum,
    band_pass,
    fast_kurtogram,
    squared_envelope,
)

#: Round-off of the same sums taken in another order or by another FFT path: ~1e-16 x
#: log2(n) relative to the largest value; 1e-12 leaves margin while a wrong design
#: (another rate, band or window length) differs by 1e-3 or more.
ROUND_OFF = 1e-12


def _close(actual, expected):
    scale = np.max(np.abs(expected))
    return np.max(np.abs(np.asarray(actual) - expected)) <= ROUND_OFF * scale


def _reference_band_pass(x, fs, band):
    lo, hi = band
    if lo <= 0:
        sos = sps.butter(fault.BANDPASS_ORDER, hi, btype='lowpass', fs=fs, output='sos')
    elif hi >= fs / 2:
        sos = sps.butter(fault.BANDPASS_ORDER, lo, btype='highpass', fs=fs, output='sos')
    else:
        sos = sps.butter(fault.BANDPASS_ORDER, [lo, hi], btype='bandpass', fs=fs, output='sos')
    return sps.sosfiltfilt(sos, x - x.mean())


@pytest.mark.parametrize('band', [(3000.0, 5000.0), (0.0, 4000.0), (2000.0, 1e9)])
def test_the_band_pass_design_follows_the_sample_rate_and_band(band):
    rng = np.random.default_rng(1)
    # Same band, three rates, then the first rate again: a design kept for the wrong rate
    # would filter another band.
    for fs in (20000.0, 48000.0, 12800.0, 20000.0):
        x = rng.normal(size=4096)
        clipped = (band[0], min(band[1], fs / 2))
        assert _close(band_pass(x, fs, band), _reference_band_pass(x, fs, clipped)), fs


def test_a_kept_design_cannot_be_changed_by_a_caller():
    sos = fault._butterworth(20000.0, 3000.0, 5000.0)
    with pytest.raises(ValueError):
        sos[0, 0] = 1.0


@pytest.mark.parametrize('n', [20000, 19999, 10007, 64])
def test_the_quadrature_is_the_imaginary_part_of_scipy_hilbert(n):
    # Even, odd, prime (next_fast_len pads it) and short lengths.
    x = np.random.default_rng(n).normal(size=n)
    expected = sps.hilbert(x, N=fault.next_fast_len(n))[:n]
    # The real part of scipy's analytic signal is x again (to round-off).
    assert _close(x, expected.real)
    assert _close(fault._quadrature(x), expected.imag)
    spectrum = fault._fft.rfft(x, n=fault.next_fast_len(n))
    assert _close(fault._quadrature(x, spectrum), expected.imag)


@pytest.mark.parametrize('n', [20000, 19999, 4000])
def test_the_whole_band_envelope_from_the_kurtogram_is_the_direct_one(n):
    fs = 20000.0
    rng = np.random.default_rng(7)
    x = rng.normal(size=n) + 3.0  # a mean, which the envelope removes
    centred = x - x.mean()
    spectrum = fault._fft.rfft(centred)
    _, _, quadrature = fault._kurtogram(centred, spectrum, fs, 3, 0.0, eligible_only=True)
    # Level 0 is taken from the Hilbert transform where n is even and a fast length.
    assert (quadrature is None) == (n % 2 == 1)
    # scipy's analytic signal of the centred window, on the FFT length the envelope takes.
    expected = np.abs(sps.hilbert(centred, N=fault.next_fast_len(n))[:n]) ** 2
    whole = (0.0, fs / 2)
    assert _close(squared_envelope(x, fs, whole), expected)
    assert _close(fault._band_envelope(x, fs, whole, centred, spectrum, quadrature), expected)
    assert _close(fault._band_envelope(x, fs, whole, centred, spectrum), expected)
    assert _close(fault._band_envelope(x, fs, whole), expected)
    # Not the whole band: filtered as before, whatever is passed.
    band = (2000.0, 6000.0)
    kept = centred.copy()
    filtered = fault._band_envelope(x, fs, band, centred, spectrum, quadrature)
    assert _close(
        filtered,
        np.abs(sps.hilbert(_reference_band_pass(x, fs, band), N=fault.next_fast_len(n))[:n]) ** 2,
    )
    # The filter of the kurtogram's centred window is band_pass's of x - its mean: the same
    # arithmetic, so the same bits; and the window is left as it was (worked in place, the
    # envelope must not touch it: the size estimate takes it afterwards).
    assert np.array_equal(filtered, squared_envelope(x, fs, band))
    assert np.array_equal(centred, kept)


@pytest.mark.parametrize('min_bandwidth', [0.0, 700.0, 1300.0, 2600.0, 9000.0, 1e6])
def test_the_eligible_levels_choose_what_the_whole_kurtogram_chooses(min_bandwidth):
    fs = 20000.0
    rng = np.random.default_rng(int(min_bandwidth) % 1000)
    for _ in range(5):
        x = rng.normal(size=20000)
        # Bursts in one band make some band impulsive: the choice is not always the first.
        t = np.arange(len(x)) / fs
        x += 3 * np.sin(2 * np.pi * 4200 * t) * (np.sin(2 * np.pi * 37 * t) > 0.98)
        band, kurtosis_map = fast_kurtogram(x, fs, min_bandwidth=min_bandwidth)
        centred = x - x.mean()
        (best, chosen), rows, _ = fault._kurtogram(
            centred, fault._fft.rfft(centred), fs, 6, min_bandwidth, eligible_only=True
        )
        assert chosen == band
        expected = [v for _, lo, hi, v in kurtosis_map.bands() if (lo, hi) == band]
        assert fault._band_kurtosis(rows, band) == expected[-1]
        # diagnose takes the chosen band's kurtosis from the choice: the map's value (no
        # choice, min_bandwidth above fs/2: -inf, and diagnose looks the band up instead).
        assert best == expected[-1] if best > -math.inf else min_bandwidth > fs / 2
        # Only the levels down to the narrowest band that may be chosen are computed.
        assert len(rows) <= len(kurtosis_map.levels)


def test_hann_windows_are_kept_per_length():
    for n in (1000, 1200, 1000, 333):
        x = np.random.default_rng(n).normal(size=n)
        window = np.hanning(n)
        n_fft = fault.next_fast_len(n)
        expected = 2.0 * np.abs(np.fft.rfft((x - x.mean()) * window, n=n_fft)) / window.sum()
        frequency, amplitude = amplitude_spectrum(x, 5000.0)
        assert _close(amplitude, expected), n
        assert len(frequency) == n_fft // 2 + 1


@pytest.mark.parametrize('n', [19968, 19971, 2500, 300])
def test_the_batched_jackknife_correlations_are_the_segments_own(n):
    # Equal and unequal segments; 300 samples: segments of 37-38, shorter than the lags.
    x = np.random.default_rng(n).random(n)
    batched = fault._segment_autocorrelations(x, fault.SIZE_JACKKNIFE_SEGMENTS, 41)
    for row, part in zip(batched, np.array_split(x, fault.SIZE_JACKKNIFE_SEGMENTS), strict=True):
        assert _close(row, fault._autocorrelation(part, 41))


def test_the_jackknife_peaks_are_those_of_lag_peak():
    rng = np.random.default_rng(5)
    rows = rng.normal(size=(40, 60))
    rows[0, 10] = rows[1, 45] = 50.0  # a maximum on each edge of the range 10..45
    rows[2, 20:23] = 9.0  # a flat top (curvature 0: no offset)
    got = fault._lag_peak_positions(rows, 10, 45)
    expected = [fault._lag_peak(row, 10, 45)[0] for row in rows]
    np.testing.assert_array_equal(got, expected)


def test_the_size_map_gives_the_revalidated_defects_lengths():
    model = load_model('b218', 'config/defects/fig14.yaml')
    mapping = PassageTimeModel.from_model(model)
    for theta in (1e-6, 0.01, 0.07, 1.0, math.pi):
        resized = dataclasses.replace(model.defect, angular_length=theta)
        expected = fault.effective_angular_length(resized, mapping.outer_raceway_radius)
        assert mapping.effective_length(theta) == expected
        assert mapping.effective_length(np.float64(theta)) == expected
    assert model.defect.angular_length != 1.0  # the configured defect is left alone
    for bad in (0.0, -0.1, 4.0, math.nan):
        with pytest.raises(ValueError, match='angular_length'):
            mapping.effective_length(bad)


def test_the_neighbour_maximum_is_ndimage_maximum_filter():
    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 10, 1149):
        values = rng.random(n)
        np.testing.assert_array_equal(
            hypotheses._neighbour_maximum(values), ndimage.maximum_filter1d(values, size=3)
        )


def test_the_dilation_is_ndimage_binary_dilation():
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 7, 200):
        for density in (0.0, 0.02, 0.3):
            mask = rng.random(n) < density
            mask[0] = n > 3 and density > 0  # lines at the ends
            mask[-1] = n > 4 and density > 0
            np.testing.assert_array_equal(
                hypotheses._dilate(mask, hypotheses.FLOOR_GUARD_BINS),
                ndimage.binary_dilation(mask, iterations=hypotheses.FLOOR_GUARD_BINS),
            )


@pytest.mark.parametrize('n, max_lag', [(19968, 42), (19971, 41), (2000, 100), (500, 70)])
def test_the_whole_window_correlation_from_its_segments_is_the_direct_one(n, max_lag):
    # A positive signal with a mean (a squared residual is one): the segments' means differ
    # from the whole's, which the recombination must account for. 500 samples: the lags
    # reach past a segment (62), and the transform is used instead.
    x = np.random.default_rng(n).random(n) ** 2 + 3.0
    # Two lag ranges on one length: the kept index tables are those of each.
    for lags in (max_lag, max_lag - 3, max_lag):
        parts = fault._segment_autocorrelations(x, fault.SIZE_JACKKNIFE_SEGMENTS, lags)
        assert _close(fault._whole_from_segments(x, parts), fault._autocorrelation(x, lags))
    layout = fault._segment_layout(n, fault.SIZE_JACKKNIFE_SEGMENTS, max_lag)
    assert (layout is None) == (n == 500)
    assert layout is None or not any(table.flags.writeable for table in layout)


@pytest.mark.parametrize('n, max_lag', [(20000, 32), (4001, 32), (40, 39), (5, 1)])
def test_the_direct_lag_products_are_the_transforms(n, max_lag):
    # A mean left in (the products are of x as given); the longest lag one below n.
    x = np.random.default_rng(n).normal(size=n) + 0.5
    centred = x - x.mean()
    assert _close(fault._lag_products(centred, max_lag), fault._autocorrelation(x, max_lag))
    expected = [float(np.dot(x[: n - k], x[k:])) for k in range(max_lag + 1)]
    assert _close(fault._lag_products(x, max_lag), np.array(expected))


def test_the_prediction_residual_is_the_lfilter_of_the_yule_walker_fit():
    from scipy import linalg

    x = np.random.default_rng(11).normal(size=5000)
    x = np.convolve(x, [1.0, 0.9, 0.5], mode='same') + 0.2  # coloured, with a mean
    centred = x - x.mean()
    order = fault.SIZE_AR_ORDER
    r = fault._autocorrelation(centred, order)
    r[0] *= 1 + fault.SIZE_AR_LOADING
    coefficients = linalg.solve_toeplitz(r[:order], r[1 : order + 1])
    expected = sps.lfilter(np.concatenate(([1.0], -coefficients)), [1.0], centred)[order:]
    # The Toeplitz system's condition number (~1e2 here) multiplies the round-off.
    assert np.max(np.abs(fault.prediction_residual(x) - expected)) <= 1e-10 * np.max(
        np.abs(expected)
    )


def _reference_kurtosis(spectrum, n, count):
    """Spectral kurtosis of each of ``count`` equal bands by the definition (issue 11's before).

    Each band's complex envelope from its bins zero-padded x 2 (2 x bins samples), then
    <|c|^4> / <|c|^2>^2 - 2, with numpy's means.
    """
    width = (n // 2) // count
    envelope = np.fft.ifft(spectrum[: count * width].reshape(count, width), n=2 * width, axis=1)
    power = np.abs(envelope) ** 2
    return (power**2).mean(axis=1) / power.mean(axis=1) ** 2 - 2.0


def _impulsive(n, fs, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    x = rng.normal(size=n)
    return x + 4 * np.sin(2 * np.pi * 0.21 * fs * t) * (np.sin(2 * np.pi * 41 * t) > 0.97)


@pytest.mark.parametrize('n', [20000, 48828, 97656, 10007, 4096])
def test_the_kurtogram_gives_the_kurtosis_of_the_twice_oversampled_envelope(n):
    # 20000: the 3-band level has 3333 bins (2 x 3333 = 2 3 11 101, taken at 6750 samples);
    # 48828 and 97656: the MFPT records' rates over 1 s; 10007: odd, a prime.
    fs = float(n)
    x = _impulsive(n, fs, n)
    centred = x - x.mean()
    spectrum = fault._fft.rfft(centred)
    (_, band), rows, quadrature = fault._kurtogram(
        centred, spectrum, fs, 6, 0.0, eligible_only=False
    )
    best = (-np.inf, None)
    for level, edges, kurtosis in rows:
        count = len(kurtosis)
        expected = _reference_kurtosis(spectrum, n, count)
        # The ratio <|c|^4> / <|c|^2>^2 (~2-10) agrees to round-off; the kurtosis itself is
        # that minus 2, so compare relative to the ratio, not to the kurtosis (near 0 for
        # Gaussian bands, where subtracting 2 cancels the leading digits).
        assert np.max(np.abs(kurtosis - expected) / (expected + 2)) <= ROUND_OFF, count
        assert level == math.log2(count)
        i = int(np.argmax(expected))
        if expected[i] > best[0]:
            best = (expected[i], (float(edges[i]), float(edges[i + 1])))
    assert band == best[1]
    # Level 0 comes from the Hilbert transform (used again for the envelope) where n is even
    # and a fast length (20000, 4096); elsewhere from the transform the other levels take.
    if n % 2 == 0 and fault.next_fast_len(n) == n:
        assert _close(quadrature, sps.hilbert(centred).imag)
    else:
        assert quadrature is None


@pytest.mark.parametrize('count, width', [(2, 5000), (3, 3333), (6, 1666), (5, 101), (1, 24414)])
def test_the_band_envelopes_are_the_scaled_inverse_transforms_reversed(count, width):
    # (1, 24414): level 0 of a 1 s window at 48828 Hz (not a fast length, so from the bins).
    spectrum = np.fft.rfft(_impulsive(2 * count * width + 7, 20000.0, width))
    got = fault._band_envelopes(spectrum, count, width)
    samples = fault._envelope_samples(width)
    assert got.shape == (count, samples)
    bins = spectrum[: count * width].reshape(count, width)
    expected = samples * np.fft.ifft(bins, n=samples, axis=1)
    # Sample m of the forward transform is sample -m (mod M) of M x the inverse one; the
    # even samples come first, then the odd ones (the two half-length transforms).
    forward = np.roll(expected[:, ::-1], 1, axis=1)
    assert _close(got, np.concatenate((forward[:, 0::2], forward[:, 1::2]), axis=1))


@pytest.mark.parametrize('width', [3333, 1666, 2500, 101])
def test_envelope_samples_below_twice_the_bins_minus_one_change_the_kurtosis(width):
    # The bound the kurtogram's fast lengths rest on is tight: from 2 width - 1 samples on
    # the kurtosis is that of 2 width samples, with one sample fewer it is not (|c|^2's
    # highest and lowest frequencies then alias onto DC in <|c|^4>).
    rng = np.random.default_rng(width)
    bins = rng.normal(size=width) + 1j * rng.normal(size=width)
    bins[: width // 10] *= 6  # a coloured band: its |c|^2 has strong high harmonics

    def kurtosis(samples):
        power = np.abs(np.fft.ifft(bins, n=samples)) ** 2
        return (power**2).mean() / power.mean() ** 2 - 2.0

    reference = kurtosis(2 * width)
    assert fault._envelope_samples(width) >= 2 * width - 1
    for samples in (2 * width - 1, fault._envelope_samples(width), 3 * width):
        assert abs(kurtosis(samples) - reference) <= ROUND_OFF * (reference + 2), samples
    # Round-off is ~1e-15 of the ratio; the alias moves it by ~1e-4 or more.
    assert abs(kurtosis(2 * width - 2) - reference) > 1e3 * ROUND_OFF * (reference + 2)


def test_the_short_median_is_numpys():
    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 34, 35, 301):
        values = rng.normal(size=n)
        values[: n // 3] = values[0]  # ties
        assert fault._median(values) == float(np.median(values)), n


def test_the_pearson_correlation_is_numpys():
    rng = np.random.default_rng(6)
    for n in (3, 4, 7, 20):
        a, b = rng.random(n), rng.random(n) * 1e-3
        expected = float(np.corrcoef(a, b)[0, 1])
        assert abs(fault._pearson(a.tolist(), b.tolist()) - expected) <= ROUND_OFF, n
    assert fault._pearson([1.0, 2.0, 3.0], [2.0, 4.0, 6.0]) == pytest.approx(1.0, abs=1e-15)
    # Constant (every deviation from the mean 0): no correlation, where numpy.std is 0.
    assert fault._pearson([0.5, 0.5, 0.5], [1.0, 2.0, 3.0]) is None
    assert fault._pearson([1.0, 2.0, 3.0], [5.0, 5.0, 5.0]) is None
    # 0.1 three times has a mean one ulp off 0.1: numpy.std is not 0 there, and neither
    # is it constant here (numpy.corrcoef gives 0).
    assert fault._pearson([0.1, 0.1, 0.1], [1.0, 2.0, 3.0]) == float(
        np.corrcoef([0.1, 0.1, 0.1], [1.0, 2.0, 3.0])[0, 1]
    )


def _reference_noise_floor(amplitude, step, half_width):
    """The running-median floor as before issue 11: sliding windows, numpy.nanmedian."""
    n = len(amplitude)
    half = max(int(round(half_width / step)), hypotheses.MIN_FLOOR_HALF_BINS)
    stride = max(1, int(round(hypotheses.FLOOR_STEP_FRACTION * half)))
    centres = np.minimum(np.arange(0, n + stride, stride), n - 1)
    values = np.array(amplitude, dtype=float)
    values[: hypotheses.FLOOR_FIRST_BIN] = np.nan
    for _ in range(2):
        padded = np.concatenate((np.full(half, np.nan), values, np.full(half, np.nan)))
        windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)[centres]
        medians = np.nanmedian(windows, axis=1)
        good = np.isfinite(medians) & (medians > 0)
        floor = np.interp(np.arange(n), centres[good], medians[good])
        lines = ndimage.binary_dilation(
            amplitude > hypotheses.FLOOR_OUTLIER_RATIO * floor,
            iterations=hypotheses.FLOOR_GUARD_BINS,
        )
        values = np.where(lines, np.nan, amplitude)
        values[: hypotheses.FLOOR_FIRST_BIN] = np.nan
    return np.maximum(floor, np.finfo(float).tiny)


def test_the_noise_floor_with_kept_window_grids_is_the_direct_one():
    rng = np.random.default_rng(7)
    # Two lengths and half-widths, then the first again: a grid kept for the wrong length
    # or half-width would take other bins.
    for n, half_width in ((1149, 2.76), (3000, 1.0), (1149, 1.5), (1149, 2.76)):
        step = 0.03
        amplitude = rng.rayleigh(size=n) * np.linspace(2.0, 1.0, n)
        amplitude[rng.integers(10, n, 12)] *= 30  # lines, masked in the second pass
        np.testing.assert_array_equal(
            hypotheses.noise_floor(amplitude, step, half_width),
            _reference_noise_floor(amplitude, step, half_width),
        )


def test_the_noise_floor_redoes_only_the_windows_that_lost_bins():
    rng = np.random.default_rng(8)
    step, half_width = 0.03, 2.76
    n = 1149
    noise = rng.rayleigh(size=n)
    cases = {'no lines (one pass)': noise.copy()}
    lines = noise.copy()
    lines[[100, 101, 640, 1140]] *= 40  # one line near the end: its windows are clipped
    cases['lines'] = lines
    gaps = lines.copy()
    gaps[[5, 300, 301, 641]] = np.nan  # NaN bins (one inside a line's guard) are left out
    cases['NaN bins'] = gaps
    cases['shorter than a window'] = noise[:40] * np.linspace(1.0, 3.0, 40)
    for name, amplitude in cases.items():
        np.testing.assert_array_equal(
            hypotheses.noise_floor(amplitude, step, half_width),
            _reference_noise_floor(amplitude, step, half_width),
            err_msg=name,
        )
    # Nothing usable (no finite median > 0): the floor is the smallest normal number.
    np.testing.assert_array_equal(
        hypotheses.noise_floor(np.zeros(200), step, half_width), np.full(200, np.finfo(float).tiny)
    )


def test_the_window_counts_are_the_finite_values_in_each_window():
    rng = np.random.default_rng(10)
    n, half = 300, 50
    centres, _, inside = hypotheses._floor_windows(n, half)
    for density in (0.0, 0.05, 0.5, 1.0):
        values = rng.random(n)
        values[rng.random(n) < density] = np.nan
        padded = np.concatenate((np.full(half, np.nan), values, np.full(half, np.nan)))
        windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)[centres]
        np.testing.assert_array_equal(
            hypotheses._window_counts(values, centres, half, inside),
            np.count_nonzero(~np.isnan(windows), axis=1),
        )


def _random_orders(rng):
    return hypotheses.FaultOrders(
        bpfo=rng.uniform(2.0, 8.0),
        bpfi=rng.uniform(4.0, 11.0),
        bsf=rng.uniform(1.0, 4.0),
        ftf=rng.uniform(0.3, 0.45),
    )


def test_the_stacked_first_searches_are_each_patterns_own():
    rng = np.random.default_rng(12)
    for trial in range(30):
        # Other harmonics counts and slip bands: patterns of other line and candidate counts.
        config = fault.DiagnosisConfig(
            harmonics=int(rng.integers(1, 6)),
            slip_tolerance=rng.uniform(0.005, 0.03),
            rolling_element_slip_tolerance=rng.uniform(0.02, 0.06),
        )
        orders = _random_orders(rng) if trial % 3 else hypotheses.FaultOrders(bpfo=3.3)
        pattern_list = hypotheses.patterns(orders, config)
        n, step = 1149, 0.03
        amplitude = rng.rayleigh(size=n)
        amplitude[rng.integers(3, n, 20)] *= rng.uniform(2, 30, 20)  # lines, some found
        ratio = amplitude / np.median(amplitude)
        zmax = hypotheses._neighbour_maximum(ratio)
        searches, grids, _ = hypotheses._first_searches(
            pattern_list, step, amplitude, ratio, zmax, 2.5
        )
        none = np.zeros(n, dtype=bool)
        for pattern, search, grid in zip(pattern_list, searches, grids, strict=True):
            expected_grid = hypotheses._candidates(pattern, step, n - 1)
            for got, expected in zip(grid, expected_grid, strict=True):
                np.testing.assert_array_equal(got, expected)
            expected = hypotheses._search(pattern, step, amplitude, ratio, zmax, none, 2.5)
            # The same sums in the same order: equal, not only close.
            assert search.indicator == expected.indicator
            assert search.candidate == expected.candidate
            assert search.matched == expected.matched
            for field in ('peaks', 'ratios', 'found'):
                np.testing.assert_array_equal(getattr(search, field), getattr(expected, field))


def test_the_highest_order_is_the_highest_of_every_line():
    rng = np.random.default_rng(13)
    for _ in range(200):
        config = fault.DiagnosisConfig(
            harmonics=int(rng.integers(1, 8)),
            slip_tolerance=rng.uniform(0.001, 0.05),
            rolling_element_slip_tolerance=rng.uniform(0.001, 0.08),
        )
        pattern_list = hypotheses.patterns(_random_orders(rng), config)
        expected = max(
            float(np.max(p.multipliers * p.fundamental * (1 + p.tolerance) + p.offsets))
            for p in pattern_list
        )
        assert hypotheses.highest_order(pattern_list) == expected


def _reference_peaks(centres, amplitude, masked):
    """Each line's peak as the per-line slices found it: the first largest unmasked bin in
    max(c - 1, 1) .. min(c + 1, last - 1), or the lowest of them when all are masked."""
    last = len(amplitude) - 1
    peaks = []
    for c in centres:
        lo, hi = max(c - 1, 1), min(c + 1, last - 1)
        free = [b for b in range(lo, hi + 1) if not masked[b]]
        peaks.append(max(free, key=lambda b: (amplitude[b], -b)) if free else lo)
    return np.array(peaks)


def test_the_line_peaks_are_the_slices_first_largest_unmasked_bin():
    orders = hypotheses.FaultOrders(bpfo=3.1, bpfi=4.7, bsf=1.3, ftf=0.4)
    config = fault.DiagnosisConfig(harmonics=3)
    rng = np.random.default_rng(9)
    # Lines past the end (40 bins of 0.05 orders: clipped to the last bin), inside, and on
    # the first bins (2 orders a bin: the shaft line on bin 0).
    for n, step in ((40, 0.05), (200, 0.05), (60, 2.0)):
        for density in (0.0, 0.1, 0.6, 1.0):
            # Quantised amplitudes: ties between neighbours, which the first bin wins.
            amplitude = rng.integers(1, 4, size=n).astype(float)
            masked = rng.random(n) < density
            ratio = amplitude / 1.5
            zmax = hypotheses._neighbour_maximum(ratio)
            for pattern in hypotheses.patterns(orders, config):
                grid = hypotheses._candidates(pattern, step, n - 1)
                search = hypotheses._search(
                    pattern, step, amplitude, ratio, zmax, masked, 2.0, grid
                )
                z = hypotheses._neighbour_maximum(np.where(masked, 1.0, ratio))
                score = (pattern.weights[:, None] * z[grid[1]]).sum(axis=0)
                centres = grid[1][:, int(np.argmax(score))]
                i = _reference_peaks(centres, amplitude, masked)
                np.testing.assert_array_equal(search.peaks, np.where(masked[i], centres, i))
                np.testing.assert_array_equal(search.found, ~masked[i] & (ratio[i] >= 2.0))


def _reference_cover(bins, centres, reach):
    """_cover's definition: a slice of +-reach around each centre, clipped to the mask."""
    mask = np.zeros(bins, dtype=bool)
    for centre in centres:
        mask[max(0, centre - reach) : centre + reach + 1] = True
    return mask


def test_the_cover_of_one_reach_is_the_slices():
    rng = np.random.default_rng(4)
    # Centres on the first and last bins and past the end (the slices' ends clip them),
    # reach 0 (the centres alone) to wider than the mask; none at all.
    for bins, reach in ((50, 2), (50, 0), (7, 9), (1149, 2), (300, 3)):
        for count in (0, 1, 5, 40):
            centres = rng.integers(0, bins + 4, size=count)
            centres[: min(count, 2)] = (0, bins - 1)[: min(count, 2)]
            expected = _reference_cover(bins, centres.tolist(), reach)
            np.testing.assert_array_equal(hypotheses._cover(bins, centres, reach), expected)
    # The shaft orders of a 1 s window as score_hypotheses gives them (a Python int reach).
    centres = np.rint(np.arange(1, 35) / 0.03).astype(int)
    expected = _reference_cover(1149, centres.tolist(), hypotheses.COINCIDENCE_BINS)
    np.testing.assert_array_equal(
        hypotheses._cover(1149, centres, hypotheses.COINCIDENCE_BINS), expected
    )


def test_the_spectrum_of_an_owned_envelope_is_amplitude_spectrum():
    for n, rate in ((1000, 5000.0), (1000, 20000.0), (1201, 5000.0)):
        x = np.random.default_rng(n).normal(size=n) ** 2  # a squared envelope: mean > 0
        window = np.hanning(n)
        n_fft = fault.next_fast_len(n)
        expected = 2.0 * np.abs(np.fft.rfft((x - x.mean()) * window, n=n_fft)) / window.sum()
        frequency, amplitude = fault._owned_amplitude_spectrum(x.copy(), rate)
        # The same operations in the same order: the same numbers, not only to round-off.
        np.testing.assert_array_equal(amplitude, amplitude_spectrum(x, rate)[1])
        assert _close(amplitude, expected), (n, rate)
        # The axis is kept per (length, rate) and cannot be changed by a caller.
        np.testing.assert_array_equal(frequency, np.fft.rfftfreq(n_fft, 1.0 / rate))
        assert not frequency.flags.writeable
        public = amplitude_spectrum(x, rate)[0]
        assert public.flags.writeable and public is not frequency


def test_the_residual_of_a_centred_signal_is_prediction_residual():
    x = np.random.default_rng(3).normal(size=4000) + 0.3
    np.testing.assert_array_equal(
        fault._centred_residual(x - x.mean()), fault.prediction_residual(x)
    )
    np.testing.assert_array_equal(
        fault._centred_residual(x - x.mean(), 8), fault.prediction_residual(x, 8)
    )


def test_the_kept_toeplitz_index_gathers_scipys_toeplitz():
    from scipy import linalg

    r = np.random.default_rng(5).normal(size=40)
    for size in (32, 5, 32, 1):
        np.testing.assert_array_equal(r[numerics._toeplitz_index(size)], linalg.toeplitz(r[:size]))
    assert not numerics._toeplitz_index(32).flags.writeable
