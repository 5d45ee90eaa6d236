"""
Input-rate check: whether each input arrives about as often as it should.

A sensor that drops to half rate (a loose cable, a saturated link, a wrong
driver setting) still looks "fresh" to the staleness check. Counting each
input's messages per diagnostics period and comparing with the expected rate
catches it. State is one small dataclass; the judgement is a pure function.
"""

from __future__ import annotations

import dataclasses

from acbb_ros.monitor.core import OK, STALE, WARN, Status

#: Inputs checked, in the order reported.
RATE_INPUTS = ('speed', 'load', 'vibration')


@dataclasses.dataclass
class RateCounter:
    """Messages received per input since ``since_ns`` [ns] (node clock)."""

    since_ns: int
    counts: dict = dataclasses.field(default_factory=lambda: dict.fromkeys(RATE_INPUTS, 0))

    def count(self, role):
        self.counts[role] += 1

    def take(self, now_ns):
        """Return ({role: count}, elapsed [s]) since the last take and start a new interval."""
        counts, elapsed = dict(self.counts), (now_ns - self.since_ns) * 1e-9
        self.counts = dict.fromkeys(RATE_INPUTS, 0)
        self.since_ns = now_ns
        return counts, elapsed


def rate_status(expected_hz, counts, elapsed_s, tolerance):
    """
    Return the ``input rates`` Status of one interval.

    Parameters
    ----------
    expected_hz : dict
        role -> expected rate [Hz]; 0 means not checked.
    counts : dict
        role -> messages received in the interval.
    elapsed_s : float
        Length of the interval [s].
    tolerance : float
        Relative difference |measured - expected| / expected that is still OK.

    Returns
    -------
    Status
        OK when every checked rate is within the tolerance, WARN naming the
        inputs that are not, STALE when no interval has elapsed yet.

    """
    values = {}
    off = []
    for role in RATE_INPUTS:
        expected = float(expected_hz.get(role, 0.0))
        measured = counts.get(role, 0) / elapsed_s if elapsed_s > 0 else float('nan')
        values[f'{role}_expected_hz'] = expected
        values[f'{role}_measured_hz'] = measured
        if expected > 0 and elapsed_s > 0 and abs(measured - expected) > tolerance * expected:
            off.append(f'{role} {measured:.3g} Hz (expected {expected:g} Hz)')
    values['interval_s'] = elapsed_s
    if elapsed_s <= 0:
        return Status('input rates', STALE, 'no interval measured yet', values)
    if off:
        return Status('input rates', WARN, 'input rate off: ' + ', '.join(off), values)
    return Status('input rates', OK, 'input rates as expected', values)
