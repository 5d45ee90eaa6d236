"""Each ball's force balance rebuilt from the reported state and docs/model.md §4 (vector form).

Independent of the solver's internal equations: the contact forces and angles
it reports, the centrifugal force and the gyroscopic friction computed here
from the kinematics of §6, and the friction direction derived in §4 must
add up to zero on every ball.
"""

import numpy as np
import pytest

from acbb_ros.model.options import ModelOptions
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import RPM


def _kinematics(bearing, alpha_i, alpha_o, omega):
    """omega_m, omega_R, beta of §6 (outer-raceway control), written out again here."""
    g = bearing.ball_diameter / bearing.pitch_diameter
    beta = np.arctan2(np.sin(alpha_o), np.cos(alpha_o) + g)
    orbit = omega * (1 - g * np.cos(alpha_i)) / (1 + np.cos(alpha_i - alpha_o))
    spin = -omega / (
        (
            (np.cos(alpha_o) + np.tan(beta) * np.sin(alpha_o)) / (1 + g * np.cos(alpha_o))
            + (np.cos(alpha_i) + np.tan(beta) * np.sin(alpha_i)) / (1 - g * np.cos(alpha_i))
        )
        * g
        * np.cos(beta)
    )
    return orbit, spin, beta


@pytest.mark.parametrize('rpm', [3000.0, 10000.0])
@pytest.mark.parametrize('load', [Load(fz=3000.0), Load(fx=300.0, fy=-100.0, fz=2000.0, mx=5.0)])
def test_every_ball_is_in_equilibrium_with_the_derived_friction(b218, rpm, load):
    bearing = b218
    s = BearingModel(bearing, options=ModelOptions(gyro_sign=1)).solve(
        load, rpm * RPM, cage_angle=0.2
    )
    assert s.converged
    ai, ao, qi, qo = s.contact_angle_inner, s.contact_angle_outer, s.force_inner, s.force_outer
    orbit, spin, beta = _kinematics(bearing, ai, ao, rpm * RPM)
    centrifugal = 0.5 * bearing.ball_mass * bearing.pitch_diameter * orbit**2
    gyroscopic = bearing.ball_inertia * spin * orbit * np.sin(beta)  # M_g [N m], signed (< 0)
    lam_o = 2.0  # outer-raceway control
    # §4: outer friction on the ball F_o = (lam_o M_g / D)(cos a_o e_z - sin a_o e_r).
    friction_r = -(lam_o * gyroscopic / bearing.ball_diameter) * np.sin(ao)
    friction_z = (lam_o * gyroscopic / bearing.ball_diameter) * np.cos(ao)
    # Contact forces on the ball: the inner race pushes outward along its normal, the outer inward.
    radial = qi * np.cos(ai) - qo * np.cos(ao) + centrifugal + friction_r
    axial = qi * np.sin(ai) - qo * np.sin(ao) + friction_z
    # The solver converges its ball equations to ~1e-9 N; 1e-6 of the largest ball load covers
    # the rounding of the reported angles and forces.
    tolerance = 1e-6 * max(qo.max(), 1.0)
    assert np.abs(radial).max() < tolerance
    assert np.abs(axial).max() < tolerance
    # And the friction matters: the opposite direction would leave a visible imbalance.
    assert np.abs(axial - 2 * friction_z).max() > 1e3 * tolerance


def test_spec4_friction_moment_is_minus_half_lambda_mg():
    """The derivation check of §4: the friction's moment about the ball centre along e_t
    is -lam_o M_g / 2.
    """
    d, ao, mg, lam = 0.02, 0.5, -0.3, 2.0
    e_r, e_z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    e_t = np.cross(e_z, e_r)
    force = (lam * mg / d) * (np.cos(ao) * e_z - np.sin(ao) * e_r)
    arm = (d / 2) * (np.sin(ao) * e_z + np.cos(ao) * e_r)
    assert np.dot(np.cross(arm, force), e_t) == pytest.approx(-lam * mg / 2, rel=1e-12)
