"""
The diagnosis' cached designs and shared intermediate results give what computing afresh gives.

acbb_ros.diagnosis.fault keeps Butterworth designs per (sample rate, band) and Hann
windows per length, takes the kurtogram's spectrum and level-0 envelope on into the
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
def test_the_analytic_signal_is_scipy_hilbert(n):
    # Even, odd, prime (next_fast_len pads it) and short lengths.
    x = np.random.default_rng(n).normal(size=n)
    expected = sps.hilbert(x, N=fault.next_fast_len(n))[:n]
    assert _close(fault._analytic(x), expected)
    spectrum = fault._fft.rfft(x, n=fault.next_fast_len(n))
    assert _close(fault._analytic(x, spectrum), expected)


@pytest.mark.parametrize('n', [20000, 19999, 4000])
def test_the_whole_band_envelope_from_the_kurtogram_is_the_direct_one(n):
    fs = 20000.0
    rng = np.random.default_rng(7)
    x = rng.normal(size=n) + 3.0  # a mean, which the envelope removes
    spectrum = fault._fft.rfft(x - x.mean())
    _, _, whole = fault._kurtogram(spectrum, n, fs, 3, 0.0, eligible_only=True)
    expected = squared_envelope(x, fs, (0.0, fs / 2))
    assert _close(fault._band_envelope(x, fs, (0.0, fs / 2), spectrum, whole), expected)
    assert _close(fault._band_envelope(x, fs, (0.0, fs / 2), spectrum), expected)
    # Not the whole band: filtered as before, whatever is passed.
    band = (2000.0, 6000.0)
    assert _close(
        fault._band_envelope(x, fs, band, spectrum, whole), squared_envelope(x, fs, band)
    )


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
        (_, chosen), rows, _ = fault._kurtogram(
            fault._fft.rfft(x - x.mean()), len(x), fs, 6, min_bandwidth, eligible_only=True
        )
        assert chosen == band
        expected = [v for _, lo, hi, v in kurtosis_map.bands() if (lo, hi) == band]
        assert fault._band_kurtosis(rows, band) == expected[-1]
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


@pytest.mark.parametrize('n', [19968, 19971, 2500])
def test_the_batched_jackknife_correlations_are_the_segments_own(n):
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
    parts = fault._segment_autocorrelations(x, fault.SIZE_JACKKNIFE_SEGMENTS, max_lag)
    assert _close(fault._whole_from_segments(x, parts), fault._autocorrelation(x, max_lag))


@pytest.mark.parametrize('n', [20000, 4001])
def test_the_ar_correlation_from_the_kurtogram_spectrum_is_the_direct_one(n):
    x = np.random.default_rng(n).normal(size=n) + 0.5
    centred = x - x.mean()
    spectrum = fault._fft.rfft(centred)
    expected = fault._autocorrelation(centred, fault.SIZE_AR_ORDER)
    got = fault._autocorrelation_from_spectrum(centred, spectrum, fault.SIZE_AR_ORDER)
    assert _close(got, expected)
    assert _close(fault.prediction_residual(x, spectrum=spectrum), fault.prediction_residual(x))
