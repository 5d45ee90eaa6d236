"""Small numpy versions of the scipy routines the diagnosis uses (issue 11: start-up time).

``scipy.fft`` (which imports ``scipy.special``), ``.signal``, ``.interpolate``,
``.optimize`` and ``.linalg`` cost ~0.8 s of imports together, a third of the
budget of an ``acbb replay`` of a two-minute bag. The diagnosis needs six small
things from them; each is rebuilt here on numpy alone, the same algorithm as
scipy's where the numbers depend on it, and checked against scipy in
``test/test_numerics.py``:

==========================  ===========================================  ==================
here                        scipy                                        agreement
==========================  ===========================================  ==================
:func:`next_fast_len`       ``fft.next_fast_len``                        identical
:func:`butterworth_sos`     ``signal.butter(..., output='sos')``         identical
:class:`ZeroPhaseFilter`    ``signal.sosfiltfilt`` (default padding)     1e-12 x max|x|
:func:`brentq`              ``optimize.brentq``                          identical
:func:`solve_yule_walker`   ``linalg.solve_toeplitz(r[:n], r[1:n+1])``   round-off x cond
:class:`CubicSpline`        ``interpolate.CubicSpline`` (not-a-knot)     round-off
==========================  ===========================================  ==================

:class:`ZeroPhaseFilter` is the one that is not the same algorithm: the
recursion run sample by sample is far too slow in Python, so the two passes
are one long FFT product plus two short corrections (its docstring says why
that is the same filter to round-off); per 1 s window it takes about as long
as scipy's C recursion at 20 kHz and up to ~1.5 x at 98 kHz.
"""

import functools
import math
import sys

import numpy as np

# --- FFT lengths ------------------------------------------------------------------------

#: Prime factors of the FFT lengths pocketfft transforms fastest (scipy.fft's
#: ``next_fast_len``): 2, 3, 5 for real transforms, also 7 and 11 for complex ones.
_REAL_FACTORS = (2, 3, 5)
_COMPLEX_FACTORS = (2, 3, 5, 7, 11)


def next_fast_len(target, real=False):
    """Smallest n >= target whose prime factors are all in pocketfft's fast set.

    The same as ``scipy.fft.next_fast_len(target, real)``: 5-smooth lengths for
    real transforms, 11-smooth for complex ones.
    """
    return _next_fast_len(int(target), bool(real))


# A diagnosis asks for the same few lengths every window; the search costs ~0.1 ms.
@functools.lru_cache(maxsize=1024)
def _next_fast_len(target, real):
    if target <= 6:
        return max(target, 1)
    factors = _REAL_FACTORS if real else _COMPLEX_FACTORS
    best = 1 << (target - 1).bit_length()  # a power of two is always a candidate
    # Every product of the other factors below ``best``, topped up with powers of 2.
    products = [1]
    for factor in factors[1:]:
        grown = []
        for p in products:
            while p < best:
                grown.append(p)
                p *= factor
        products = grown
    for p in products:
        n = p
        while n < target:
            n *= 2
        best = min(best, n)
    return best


# --- Butterworth design ---------------------------------------------------------------------


def butterworth_sos(order, band, sample_rate, kind):
    """
    Digital Butterworth filter as second-order sections, as ``scipy.signal.butter``.

    The analog prototype's poles, the frequency pre-warping, the low-pass to
    low/high/band-pass transform and the bilinear transform are scipy's; the
    poles are paired with the nearest zeros, the pole closest to the unit
    circle in the last section (scipy's ``zpk2sos`` 'nearest' pairing, which for
    an even order has only complex pole pairs and real zeros to pair).

    Parameters
    ----------
    order : int
        Even prototype order (the band-pass has twice as many poles).
    band : float or (float, float)
        Corner frequency [Hz] (low- and high-pass) or (lo, hi) [Hz] (band-pass).
    sample_rate : float
        [Hz].
    kind : {'lowpass', 'highpass', 'bandpass'}

    Returns
    -------
    numpy.ndarray
        (order // 2, 6) sections (order for the band-pass) [b0 b1 b2 1 a1 a2].

    """
    if order < 2 or order % 2:
        raise ValueError(f'order: {order} is not an even number >= 2')
    normalized = 2 * np.atleast_1d(np.asarray(band, dtype=float)) / sample_rate
    if np.any(normalized <= 0) or np.any(normalized >= 1):
        raise ValueError(f'band: {band} Hz is not inside (0, fs/2 = {sample_rate / 2:g} Hz)')
    # Analog prototype: poles on the unit circle's left half, no zeros, gain 1.
    m = np.arange(-order + 1, order, 2, dtype=float)
    poles = -np.exp(1j * np.pi * m / (2 * order))
    # Pre-warped corners of the bilinear transform at fs = 2 (scipy's normalisation).
    warped = 4.0 * np.tan(np.pi * normalized / 2.0)
    if kind == 'lowpass':
        wo = float(warped[0])
        poles, zeros, gain = wo * poles, np.zeros(0), wo**order
    elif kind == 'highpass':
        wo = float(warped[0])
        gain = float(np.real(1.0 / np.prod(-poles)))
        poles, zeros = wo / poles, np.zeros(order)
    elif kind == 'bandpass':
        bw, wo = float(warped[1] - warped[0]), float(np.sqrt(warped[0] * warped[1]))
        half = (poles * bw / 2).astype(complex)
        root = np.sqrt(half**2 - wo**2)
        poles = np.concatenate((half + root, half - root))
        zeros, gain = np.zeros(order), bw**order
    else:
        raise ValueError(f"kind: {kind!r} is none of 'lowpass', 'highpass', 'bandpass'")
    # Bilinear transform (fs = 2, so 2 fs = 4); the missing zeros go to z = -1.
    degree = len(poles) - len(zeros)
    gain = gain * float(np.real(np.prod(4.0 - zeros) / np.prod(4.0 - poles)))
    zeros = np.concatenate(((4.0 + zeros) / (4.0 - zeros), -np.ones(degree)))
    poles = (4.0 + poles) / (4.0 - poles)
    return _pair_sections(zeros, poles, gain)


def _pair_sections(zeros, poles, gain):
    """Second-order sections of real zeros and complex pole pairs, scipy's 'nearest' pairing."""
    # One pole of each pair (imag > 0), ordered as scipy's _cplxreal orders them.
    upper = poles[poles.imag > 0]
    upper = upper[np.lexsort((np.abs(upper.imag), upper.real))]
    if 2 * len(upper) != len(poles) or len(zeros) != len(poles):
        raise ValueError('expected complex-conjugate pole pairs and as many real zeros')
    zeros = np.sort(zeros.real)
    sections = np.zeros((len(upper), 6))
    for index in range(len(upper) - 1, -1, -1):
        # The pole closest to the unit circle goes last, with its two nearest zeros.
        worst = int(np.argmin(np.abs(1 - np.abs(upper))))
        pole = upper[worst]
        upper = np.delete(upper, worst)
        nearest = np.argsort(np.abs(zeros - pole), kind='stable')[:2]
        pair = zeros[nearest]
        zeros = np.delete(zeros, nearest)
        sections[index, :3] = np.poly(pair).real
        sections[index, 3:] = np.poly([pole, pole.conjugate()]).real
    sections[0, :3] *= gain
    return sections


# --- zero-phase filtering -----------------------------------------------------------------

#: The impulse response is cut where its remaining tail's sum of magnitudes is
#: below this fraction of the whole sum: 1e-17 is below double round-off (eps
#: 2.2e-16), so the cut changes no output by more than the arithmetic does.
RESPONSE_TAIL = 1e-17


def _sos_response(sections, z_inverse):
    """Frequency response of the cascade and of its initial-condition response at ``z_inverse``.

    Returns (H, F): H the cascade's transfer function, F the transform of the
    output of the cascade started from :func:`sosfilt_zi`'s state (times 1)
    with no input. In the transposed direct form II that ``sosfilt`` uses, a
    section started from state (s0, s1) with no input outputs the impulse
    response of (s0 + s1 z^-1) / A(z); each later section filters it.
    """
    z1, z2 = z_inverse, z_inverse * z_inverse
    total = np.ones_like(z_inverse)
    initial = np.zeros_like(z_inverse)
    for (b0, b1, b2, _, a1, a2), (s0, s1) in zip(sections, sosfilt_zi(sections), strict=True):
        denominator = 1.0 + a1 * z1 + a2 * z2
        section = (b0 + b1 * z1 + b2 * z2) / denominator
        initial = initial * section + (s0 + s1 * z1) / denominator
        total = total * section
    return total, initial


def sosfilt_zi(sections):
    """(n_sections, 2) initial states of a step response's steady state, as scipy's ``sosfilt_zi``.

    Each section's ``lfilter_zi`` (the state for which a constant input gives a
    constant output), scaled by the DC gain of the sections before it.
    """
    states = np.empty((len(sections), 2))
    scale = 1.0
    for index, (b0, b1, b2, _, a1, a2) in enumerate(sections):
        # (I - A^T) zi = b[1:] - a[1:] b0 of the 2-state companion form, solved by hand.
        first = ((b1 - a1 * b0) + (b2 - a2 * b0)) / (1.0 + a1 + a2)
        states[index] = scale * first, scale * ((b2 - a2 * b0) - a2 * first)
        scale *= (b0 + b1 + b2) / (1.0 + a1 + a2)
    return states


def _response_length(sections):
    """
    Return L: from sample L on, the impulse and initial-state responses sum below RESPONSE_TAIL.

    A bound, not a measurement (an FFT's round-off floor, ~1e-16 of the peak,
    would hide a tail that small). With distinct poles p_i, both responses are
    sums of geometric sequences from n = 1 on: h[n] = sum_i R_i p_i^n (the
    residues of H(z) = prod B_s / A_s in z^-1) and likewise f with the residues
    of F = N_F / prod A_s, N_F = sum_s (s0 + s1 z^-1)_s prod_{t < s} A_t
    prod_{t > s} B_t (:func:`_sos_response`). So the sum of |h[n]| from L on is
    at most sum_i |R_i| |p_i|^L / (1 - |p_i|); L is the smallest length for which
    each of the 2 x 2 S terms (h's and f's) is below RESPONSE_TAIL / (4 S).
    """
    poles = np.concatenate([np.roots(section[3:]) for section in sections])
    if np.any(np.abs(poles) >= 1):
        raise ValueError('sections: the filter is not stable (a pole on or outside |z| = 1)')
    inverse = 1.0 / poles  # z^-1 at each pole
    numerators = [np.polyval(section[2::-1], inverse) for section in sections]  # B_s(z^-1)
    denominators = [np.polyval(section[:2:-1], inverse) for section in sections]  # A_s(z^-1)
    initial = np.zeros_like(poles)
    for s, (s0, s1) in enumerate(sosfilt_zi(sections)):
        term = s0 + s1 * inverse
        for t in range(len(sections)):
            if t != s:
                term = term * (denominators[t] if t < s else numerators[t])
        initial += term
    impulse = np.prod(numerators, axis=0)
    # prod_{j != i} (1 - p_j / p_i): the other poles' factors of prod A_s at p_i.
    others = np.array([np.prod(np.delete(1.0 - poles * inv, i)) for i, inv in enumerate(inverse)])
    radius = np.abs(poles)
    share = RESPONSE_TAIL / (2 * len(poles))
    length = 1
    for residue in (impulse / others, initial / others):
        weight = np.abs(residue) / (1.0 - radius)
        needed = np.log(share / np.maximum(weight, share)) / np.log(radius)
        length = max(length, int(math.ceil(float(np.max(needed)))) + 1)
    return length


class ZeroPhaseFilter:
    """
    ``scipy.signal.sosfiltfilt(sections, x)`` by FFT, for one design (build once, apply often).

    What scipy computes: x padded at both ends by ``padding`` = 3 (2 S + 1)
    samples of odd extension (2 x[0] - x[k], 2 x[-1] - x[-1-k]) to ``ext`` (n
    samples); y1 = the cascade run forward over ext from the state
    ``sosfilt_zi * ext[0]``; the cascade run over y1 reversed from
    ``sosfilt_zi * y1[-1]``; that reversed back, the padding cut off.

    Both passes are linear: a pass outputs h * input (h the impulse response,
    convolved) + start value x f (f the response to the ``sosfilt_zi`` state
    with no input). Written out, the result before the cut is, for m < n,

        out[m] = sum_{k >= 0} h[k] y1[m + k]  -  sum_{j >= n} h[j - m] y1[j]
                 + y1[n - 1] f[n - 1 - m],
        y1 = h * ext + ext[0] f   (not cut at n),

    the first sum a correlation with h, the second the part of it that falls
    beyond y1's end (the second pass never sees it). Stable responses decay
    geometrically: beyond L = :func:`_response_length` samples what is left of
    h and f sums below RESPONSE_TAIL. So: one real FFT product on a length
    >= n + L gives the correlation (|H|^2 EXT + ext[0] conj(H) F; the circular
    wrap-around only brings in terms beyond L); the end of y1 (L + 1 samples)
    and the correction are short convolutions with the first L samples of h,
    by FFT on ~2 L; the last term is added directly. Two long transforms
    instead of scipy's two passes of the recursion, at about its speed, with
    the same result to round-off of the FFTs (~1e-16 of the largest input
    magnitude times a few log2 n; test/test_numerics.py allows 1e-12).

    The frequency responses are kept per FFT length (windows of one length share them).
    """

    def __init__(self, sections):
        self.sections = np.array(sections, dtype=float)
        taps = 2 * len(self.sections) + 1
        taps -= min(int((self.sections[:, 2] == 0).sum()), int((self.sections[:, 5] == 0).sum()))
        self.padding = 3 * taps  # scipy's default padlen
        self.response_length = length = _response_length(self.sections)
        # h and f themselves (first L samples), by inverse FFT of their frequency responses on
        # a length past which both are negligible (the aliasing brings in only the tail).
        n_fft = next_fast_len(2 * length, real=True)
        total, initial = _sos_response(self.sections, _unit_circle(n_fft))
        self.impulse = np.fft.irfft(total, n_fft)[:length]
        self.initial = np.fft.irfft(initial, n_fft)[:length]
        self._spectra = {}

    def _long(self, n_fft):
        """(|H|^2, conj(H) F) on an FFT length ``n_fft``, kept."""
        found = self._spectra.get(('long', n_fft))
        if found is None:
            total, initial = _sos_response(self.sections, _unit_circle(n_fft))
            found = (total.real**2 + total.imag**2, total.conjugate() * initial)
            self._keep(('long', n_fft), found)
        return found

    def _short(self, n_fft):
        """rfft(h[:L], n_fft), kept."""
        found = self._spectra.get(('short', n_fft))
        if found is None:
            found = np.fft.rfft(self.impulse, n_fft)
            self._keep(('short', n_fft), found)
        return found

    def _keep(self, key, value):
        if len(self._spectra) >= 16:  # a few window lengths per design at most
            self._spectra.clear()
        self._spectra[key] = value

    def __call__(self, x):
        """Zero-phase filtered x (1-D, longer than the padding)."""
        x = np.asarray(x, dtype=float)
        edge, length = self.padding, self.response_length
        if x.ndim != 1 or len(x) <= edge:
            raise ValueError(f'x: must be 1-D and longer than the padding ({edge} samples)')
        ext = np.concatenate((2 * x[0] - x[edge:0:-1], x, 2 * x[-1] - x[-2 : -edge - 2 : -1]))
        n, start = len(ext), ext[0]
        # The correlation with h of y1, and of the start value's response.
        n_fft = next_fast_len(n + length, real=True)
        power, cross = self._long(n_fft)
        # In place on the transform (the same products and sum, without two more arrays
        # of n_fft / 2 + 1 complex values a call).
        spectrum = np.fft.rfft(ext, n_fft)
        spectrum *= power
        spectrum += start * cross
        out = np.fft.irfft(spectrum, n_fft)[:n]
        # y1[n - 1 .. n + L - 1] from the last L samples of ext (and the start's response).
        first = max(0, n - length)
        short = next_fast_len(n - first + length, real=True)
        h_spectrum = self._short(short)
        end = np.fft.irfft(np.fft.rfft(ext[first:], short) * h_spectrum, short)
        end = end[n - 1 - first : n + length - first]
        reach = length - (n - 1)
        if reach > 0:
            end[:reach] += start * self.initial[n - 1 : n - 1 + reach]
        last, tail = end[0], end[1:]
        # Take off what the correlation summed beyond y1's end: c[q] = sum_i h[q + i] tail[i]
        # at m = n - q, q = 1 .. L - 1 (a convolution of the reversed tail with h).
        correction = np.fft.irfft(np.fft.rfft(tail[::-1], short) * h_spectrum, short)
        q = min(length, n + 1)
        out[n - q + 1 :] -= correction[length - 1 + q - 1 : length - 1 : -1]
        # The second pass's start-value response: last x f[n - 1 - m].
        reach = min(length, n)
        out[n - reach :] += last * self.initial[reach - 1 :: -1]
        return out[edge : n - edge]


def _unit_circle(n_fft):
    """z^-1 = exp(-2 pi i k / n_fft) at the n_fft // 2 + 1 frequencies of an rfft."""
    return np.exp(-2j * np.pi * np.arange(n_fft // 2 + 1) / n_fft)


# --- root finding ------------------------------------------------------------------------

#: scipy's brentq defaults: rtol 4 eps (its smallest allowed), 100 iterations.
BRENTQ_RTOL = 4 * sys.float_info.epsilon
BRENTQ_MAXITER = 100


def brentq(f, a, b, xtol=2e-12, rtol=BRENTQ_RTOL, maxiter=BRENTQ_MAXITER):
    """
    Find a root of f in [a, b] by Brent's method: ``scipy.optimize.brentq``'s steps.

    Raises ValueError if f(a) and f(b) have the same sign or f gives NaN,
    RuntimeError if ``maxiter`` iterations do not converge (as scipy does).
    """
    if xtol <= 0:
        raise ValueError(f'xtol: too small ({xtol:g} <= 0)')
    if rtol < BRENTQ_RTOL:
        raise ValueError(f'rtol: too small ({rtol:g} < {BRENTQ_RTOL:g})')

    def value(x):
        y = float(f(x))
        if math.isnan(y):
            raise ValueError(f'the function value at x={x:f} is NaN; solver cannot converge.')
        return y

    xpre, xcur = float(a), float(b)
    fpre, fcur = value(xpre), value(xcur)
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError('f(a) and f(b) must have different signs')
    xblk = fblk = spre = scur = 0.0
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)  # secant
            else:
                dpre = (fpre - fcur) / (xpre - xcur)  # inverse quadratic
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = value(xcur)
    raise RuntimeError(f'brentq: failed to converge after {maxiter} iterations, value is {xcur}')


# --- Toeplitz solve -------------------------------------------------------------------------


def solve_yule_walker(r):
    """
    Coefficients a of T a = r[1:] with T the symmetric Toeplitz matrix of r[:-1].

    The same solution as ``scipy.linalg.solve_toeplitz(r[:-1], r[1:])`` (to
    round-off, which grows with T's condition number). scipy runs the Levinson
    recursion, O(order^2); at the diagnosis' order (32) a dense LU solve with
    partial pivoting (numpy's LAPACK gufunc, O(order^3) = ~10^4 flops) takes
    about as long (~20 us; the recursion in Python, ~200 us) and is at least as
    stable. A singular T raises numpy.linalg.LinAlgError, as scipy's does.
    """
    r = np.asarray(r, dtype=float)
    return np.linalg.solve(r[_toeplitz_index(len(r) - 1)], r[1:])


@functools.lru_cache(maxsize=16)
def _toeplitz_index(size):
    """(size, size) indices |i - j| that gather a symmetric Toeplitz matrix (read-only).

    The same for every window of one AR order: built once per order, not once a fit.
    """
    index = np.arange(size)
    table = np.abs(index[:, None] - index[None, :])
    table.flags.writeable = False
    return table


# --- cubic spline ---------------------------------------------------------------------------


def _solve_tridiagonal(lower, diagonal, upper, rhs):
    """Solve a tridiagonal system by cyclic reduction (vectorised; no per-row Python loop).

    Row i reads lower[i] x[i-1] + diagonal[i] x[i] + upper[i] x[i+1] = rhs[i]
    (lower[0] and upper[-1] unused). Each level eliminates the odd rows from the
    even ones, which halves the system; the odd unknowns follow from the even
    ones on the way back. Stable without pivoting for the spline's systems,
    whose interior rows are diagonally dominant.
    """
    n = len(diagonal)
    if n == 1:
        return rhs / diagonal
    # Pad with identity rows (0 x + 1 x + 0 x = 0) on both sides: row i is index i + 1.
    # The rows kept (0, 2, 4, ...) are then [1 : n + 1 : 2], their neighbours one
    # index either side; slices, not index arrays (views: no gathering).
    a = np.concatenate(([0.0], lower, [0.0]))
    b = np.concatenate(([1.0], diagonal, [1.0]))
    c = np.concatenate(([0.0], upper, [0.0]))
    d = np.concatenate(([0.0], rhs, [0.0]))
    a[1], c[n] = 0.0, 0.0
    keep, before, after = slice(1, n + 1, 2), slice(0, n, 2), slice(2, n + 2, 2)
    alpha = -a[keep] / b[before]
    gamma = -c[keep] / b[after]
    x = np.zeros(n + 2)
    x[keep] = _solve_tridiagonal(
        alpha * a[before],
        b[keep] + alpha * c[before] + gamma * a[after],
        gamma * c[after],
        d[keep] + alpha * d[before] + gamma * d[after],
    )
    odd, before, after = slice(2, n + 1, 2), slice(1, n, 2), slice(3, n + 2, 2)
    x[odd] = (d[odd] - a[odd] * x[before] - c[odd] * x[after]) / b[odd]
    return x[1 : n + 1]


class CubicSpline:
    """
    Not-a-knot cubic spline through (x, y), NaN outside [x[0], x[-1]].

    ``scipy.interpolate.CubicSpline(x, y, extrapolate=False)`` for 1-D y: the
    same tridiagonal system for the first derivatives (scipy's not-a-knot
    rows, which keep it tridiagonal), the same cubic per interval; solved by
    cyclic reduction instead of LAPACK's banded LU, which changes round-off only.
    """

    def __init__(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        n = len(x)
        if n < 2 or x.shape != y.shape or x.ndim != 1:
            raise ValueError('x, y: 1-D arrays of the same length >= 2 are needed')
        dx = np.diff(x)
        if np.any(dx <= 0):
            raise ValueError('x: must be strictly increasing')
        slope = np.diff(y) / dx
        if n == 2:
            s = np.array([slope[0], slope[0]])
        elif n == 3:
            # Both not-a-knot conditions are the same equation: the parabola through the points.
            matrix = np.array(
                [[1.0, 1.0, 0.0], [dx[1], 2 * (dx[0] + dx[1]), dx[0]], [0.0, 1.0, 1.0]]
            )
            s = np.linalg.solve(
                matrix,
                [2 * slope[0], 3 * (dx[0] * slope[1] + dx[1] * slope[0]), 2 * slope[1]],
            )
        else:
            lower = np.zeros(n)
            upper = np.zeros(n)
            diagonal = np.empty(n)
            rhs = np.empty(n)
            diagonal[1:-1] = 2 * (dx[:-1] + dx[1:])
            upper[1:-1] = dx[:-1]
            lower[1:-1] = dx[1:]
            rhs[1:-1] = 3 * (dx[1:] * slope[:-1] + dx[:-1] * slope[1:])
            d = x[2] - x[0]
            diagonal[0], upper[0] = dx[1], d
            rhs[0] = ((dx[0] + 2 * d) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / d
            d = x[-1] - x[-3]
            diagonal[-1], lower[-1] = dx[-2], d
            rhs[-1] = (dx[-1] ** 2 * slope[-2] + (2 * d + dx[-1]) * dx[-2] * slope[-1]) / d
            s = _solve_tridiagonal(lower, diagonal, upper, rhs)
        t = (s[:-1] + s[1:] - 2 * slope) / dx
        # Cubic of interval i in (u - x[i]): c0 u^3 + c1 u^2 + c2 u + c3 (scipy's PPoly layout).
        self.x = x
        self.c = np.stack((t / dx, (slope - s[:-1]) / dx - t, s[:-1], y[:-1]))

    def __call__(self, points):
        """Values at ``points``; NaN outside [x[0], x[-1]]."""
        points = np.asarray(points, dtype=float)
        interval = np.clip(np.searchsorted(self.x, points, side='right') - 1, 0, len(self.x) - 2)
        u = points - self.x[interval]
        c = self.c[:, interval]
        values = ((c[0] * u + c[1]) * u + c[2]) * u + c[3]
        outside = (points < self.x[0]) | (points > self.x[-1]) | np.isnan(points)
        return np.where(outside, np.nan, values)
