"""The input-rate check (acbb_ros.monitor.rates): pure arithmetic on counts."""

import math

from acbb_ros.monitor.core import OK, STALE, WARN
from acbb_ros.monitor.rates import RateCounter, rate_status

EXPECTED = {'speed': 100.0, 'load': 100.0, 'vibration': 20.0}


def test_rates_within_the_tolerance_are_ok():
    status = rate_status(EXPECTED, {'speed': 95, 'load': 104, 'vibration': 20}, 1.0, 0.2)
    assert status.level == OK
    assert status.values['speed_measured_hz'] == 95.0
    assert status.values['vibration_expected_hz'] == 20.0


def test_an_input_off_rate_warns_naming_it():
    # Half rate on load, none on vibration, speed just inside 20 %.
    status = rate_status(EXPECTED, {'speed': 81, 'load': 50, 'vibration': 0}, 1.0, 0.2)
    assert status.level == WARN
    assert 'load 50 Hz (expected 100 Hz)' in status.message
    assert 'vibration 0 Hz (expected 20 Hz)' in status.message
    assert 'speed' not in status.message
    # Twice the rate is off too (a duplicated driver, a wrong block size).
    assert (
        rate_status(EXPECTED, {'speed': 200, 'load': 100, 'vibration': 20}, 1.0, 0.2).level == WARN
    )


def test_unchecked_inputs_and_the_interval():
    status = rate_status({'speed': 0.0, 'load': 0.0, 'vibration': 0.0}, {}, 2.0, 0.2)
    assert status.level == OK and status.values['interval_s'] == 2.0
    # Counts are per interval: 100 messages in 2 s is 50 Hz.
    assert (
        rate_status(EXPECTED, {'speed': 100, 'load': 200, 'vibration': 40}, 2.0, 0.2).level == WARN
    )
    stale = rate_status(EXPECTED, {}, 0.0, 0.2)
    assert stale.level == STALE and math.isnan(stale.values['speed_measured_hz'])


def test_counter_restarts_each_interval():
    counter = RateCounter(since_ns=0)
    for _ in range(3):
        counter.count('speed')
    counter.count('vibration')
    counts, elapsed = counter.take(500_000_000)
    assert counts == {'speed': 3, 'load': 0, 'vibration': 1} and elapsed == 0.5
    counts, elapsed = counter.take(1_500_000_000)
    assert counts == {'speed': 0, 'load': 0, 'vibration': 0} and elapsed == 1.0
