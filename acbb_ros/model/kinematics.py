"""Ball kinematics under outer-raceway control and the defect frequencies (docs/model.md §6).

The functions take cosines and sines of the contact angles rather than the
angles, because that is what the solver's unknowns give directly, and they are
written with plain arithmetic so that complex arguments pass through unchanged
(the solver differentiates them by complex step).
"""

from dataclasses import dataclass

import numpy as np


def outer_control_speeds(cos_inner, sin_inner, cos_outer, sin_outer, diameter_ratio):
    """Speed ratios of a ball under outer-raceway control.

    Parameters
    ----------
    cos_inner, sin_inner, cos_outer, sin_outer : array_like
        Cosines and sines of the inner and outer contact angles (real or complex).
    diameter_ratio : float
        gamma' = D/Dm.

    Returns
    -------
    orbit : array_like
        omega_m / omega, orbital (cage) speed of the ball over ring speed.
    spin : array_like
        omega_R / omega, spin about the ball's own axis (negative).
    sin_pitch : array_like
        sin(beta), beta the pitch angle of the spin axis.
    """
    g = diameter_ratio
    tan_pitch = sin_outer / (cos_outer + g)
    cos_pitch = 1 / np.sqrt(1 + tan_pitch**2)
    orbit = (1 - g * cos_inner) / (1 + cos_inner * cos_outer + sin_inner * sin_outer)
    spin = -1 / (
        (
            (cos_outer + tan_pitch * sin_outer) / (1 + g * cos_outer)
            + (cos_inner + tan_pitch * sin_inner) / (1 - g * cos_inner)
        )
        * g
        * cos_pitch
    )
    return orbit, spin, tan_pitch * cos_pitch


def outer_control_orbit(cos_inner, sin_inner, cos_outer, sin_outer, diameter_ratio):
    """Orbital speed ratio o = omega_m / omega and its slopes along the contact angles.

    o = (1 - gamma' cos a_i) / (1 + cos(a_i - a_o)) (outer-raceway control).

    Parameters
    ----------
    cos_inner, sin_inner, cos_outer, sin_outer : array_like
        Cosines and sines of the inner and outer contact angles a_i, a_o.
    diameter_ratio : float
        gamma' = D/Dm.

    Returns
    -------
    orbit : array_like
        o = omega_m / omega.
    orbit_inner, orbit_outer : array_like
        do/da_i and do/da_o [1/rad].

    Notes
    -----
    The solver's analytic Jacobian needs nothing else from the kinematics:
    with tan beta = sin a_o / (cos a_o + gamma') the spin ratio of
    :func:`outer_control_speeds` simplifies to omega_R / omega = -o R / gamma'
    and sin beta = sin a_o / R, with R = |(cos a_o + gamma', sin a_o)| (for
    cos a_o + gamma' > 0, i.e. any contact angle below 90 deg), so that

        omega_R omega_m sin(beta) = -omega^2 o^2 sin(a_o) / gamma'.

    The centrifugal force and the gyroscopic moment are then both o^2 times a
    function of a_o alone (tested against the full formulas).
    """
    g = diameter_ratio
    cos_d = cos_inner * cos_outer + sin_inner * sin_outer  # cos(a_i - a_o)
    sin_d = sin_inner * cos_outer - cos_inner * sin_outer
    inverse = 1 / (1 + cos_d)
    orbit = (1 - g * cos_inner) * inverse
    turn = orbit * sin_d
    return orbit, (g * sin_inner + turn) * inverse, -turn * inverse


@dataclass(frozen=True)
class DefectFrequencies:
    """Characteristic defect frequencies [Hz] at one operating point."""

    ftf: float  #: fundamental train (cage) frequency
    bpfo: float  #: ball pass frequency, outer race
    bpfi: float  #: ball pass frequency, inner race
    bsf: float  #: ball spin frequency
    contact_angle: float  #: the contact angle they were computed with [rad]

    def as_dict(self):
        return {'ftf': self.ftf, 'bpfo': self.bpfo, 'bpfi': self.bpfi, 'bsf': self.bsf}

    def as_tuple(self):
        return (self.ftf, self.bpfo, self.bpfi, self.bsf)


def defect_frequencies(bearing, shaft_speed, contact_angle):
    """FTF, BPFO, BPFI, BSF for a shaft speed [rad/s] and contact angle [rad].

    The outer ring is fixed; frequencies are magnitudes (direction-free).
    ``contact_angle`` may be an array; the fields then are arrays too.
    """
    fr = abs(shaft_speed) / (2 * np.pi)
    gamma = bearing.ball_diameter * np.cos(contact_angle) / bearing.pitch_diameter
    n = bearing.ball_count
    scalar = float if np.ndim(contact_angle) == 0 else np.asarray
    return DefectFrequencies(
        ftf=scalar(fr / 2 * (1 - gamma)),
        bpfo=scalar(n * fr / 2 * (1 - gamma)),
        bpfi=scalar(n * fr / 2 * (1 + gamma)),
        bsf=scalar(bearing.pitch_diameter / (2 * bearing.ball_diameter) * fr * (1 - gamma**2)),
        contact_angle=scalar(contact_angle),
    )


def defect_frequency_table(bearing, shaft_speed, contact_angle):
    """FTF, BPFO, BPFI, BSF [Hz] as an array (..., 4), for contact angles (...) [rad].

    The numbers of :func:`defect_frequencies`, for a batch of states.
    """
    fr = abs(shaft_speed) / (2 * np.pi)
    gamma = bearing.ball_diameter * np.cos(contact_angle) / bearing.pitch_diameter
    n = bearing.ball_count
    table = np.empty(np.shape(contact_angle) + (4,))
    outer, passing = 1 - gamma, n * fr / 2  # (each used twice: formed once)
    np.multiply(fr / 2, outer, out=table[..., 0])
    np.multiply(passing, outer, out=table[..., 1])
    np.multiply(passing, 1 + gamma, out=table[..., 2])
    np.multiply(
        bearing.pitch_diameter / (2 * bearing.ball_diameter) * fr,
        1 - gamma * gamma,
        out=table[..., 3],
    )
    return table


def nominal_cage_speed(bearing, shaft_speed):
    """omega_c = (omega/2)(1 - D cos(alpha_n)/Dm) [rad/s]: places the balls (docs/model.md §3).

    alpha_n is the bearing's nominal contact angle: alpha0 for angular
    contact, 0 for deep groove (its balls run at about 0 under a radial load).
    """
    return (
        shaft_speed
        / 2
        * (
            1
            - bearing.ball_diameter
            * np.cos(bearing.nominal_contact_angle)
            / bearing.pitch_diameter
        )
    )
