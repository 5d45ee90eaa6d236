"""The predicted defect signature at one operating point.

Every ball passes the outer-raceway defect in turn, so the bearing state is
periodic in the cage angle with one ball pitch (2 pi / N), i.e. in time with
the nominal ball-pass period 1 / BPFO. One fine sweep over a pitch therefore
gives the whole time-varying stiffness and displacement, and its Fourier
series gives their amplitudes at the harmonics of BPFO: what a defect of this
size should add to the measured vibration.
"""

from dataclasses import dataclass

import numpy as np

from acbb_ros.model.kinematics import nominal_cage_speed
from acbb_ros.model.solver import DOF_NAMES

SIGNATURE_STEPS = 360  # per ball pitch: 0.0625 deg of cage angle for 16 balls
SIGNATURE_HARMONICS = 5


@dataclass(frozen=True)
class DefectSignature:
    """Stiffness and displacement over one ball passage and their BPFO harmonics."""

    speed: float  #: [rad/s]
    load: object  #: the Load it was computed for
    frequencies: object  #: DefectFrequencies at the operating point (loaded angle)
    pass_frequency: float  #: nominal ball-pass frequency the harmonics refer to [Hz]
    time: np.ndarray  #: (M,) [s] over one ball pitch
    stiffness_diagonal: np.ndarray  #: (M, 5) [N/m, N m/rad]
    displacement: np.ndarray  #: (M, 5) [m, rad]
    stiffness_harmonics: np.ndarray  #: (H, 5) amplitude at k * pass_frequency, k = 1..H
    displacement_harmonics: np.ndarray  #: (H, 5)
    converged: bool
    #: the Sweep it comes from (ball states included): the start of the next signature
    #: sweep and of the monitor's batches (``reference`` of BearingModel.solve_batch)
    sweep: object = None

    def summary(self):
        """Flat {name: value} of the scalar part, SI units in the names' suffixes."""
        values = {f'{k}_hz': v for k, v in self.frequencies.as_dict().items()}
        values['pass_frequency_hz'] = self.pass_frequency
        for j, dof in enumerate(DOF_NAMES):
            values[f'stiffness_{dof}_mean'] = float(self.stiffness_diagonal[:, j].mean())
            values[f'displacement_{dof}_mean'] = float(self.displacement[:, j].mean())
            for k in range(self.stiffness_harmonics.shape[0]):
                values[f'stiffness_{dof}_h{k + 1}'] = float(self.stiffness_harmonics[k, j])
                values[f'displacement_{dof}_h{k + 1}'] = float(self.displacement_harmonics[k, j])
        return values


def harmonic_amplitudes(samples, count):
    """Amplitudes of harmonics 1..count of one period sampled uniformly.

    Shapes (M, ...) -> (count, ...).
    """
    spectrum = np.fft.rfft(samples, axis=0) / samples.shape[0]
    return 2 * np.abs(spectrum[1 : count + 1])


def defect_signature(
    model,
    load,
    speed,
    steps=SIGNATURE_STEPS,
    harmonics=SIGNATURE_HARMONICS,
    initial=None,
    reference=None,
):
    """Sweep one ball pitch, centred on a ball passing the defect centre.

    ``initial`` (a Solution) or, better, ``reference`` (an earlier
    signature's ``sweep``, at a nearby load and speed) is where the sweep
    starts (see BearingModel.sweep); either only saves work.
    """
    n = model.bearing.ball_count
    pitch = 2 * np.pi / n
    centre = model.defect.center_azimuth if model.defect is not None else 0.0
    # Cage angles that carry ball 1 from half a pitch before to half a pitch
    # after the defect centre.
    cage = centre - pitch / 2 + pitch * np.arange(steps) / steps
    sweep = model.sweep(load, speed, cage, initial=initial, reference=reference)
    diagonal = np.diagonal(sweep.stiffness, axis1=1, axis2=2)
    cage_speed = abs(nominal_cage_speed(model.bearing, speed))
    time = (cage - cage[0]) / cage_speed if cage_speed > 0 else np.full(steps, np.nan)
    middle = sweep.step(steps // 2)
    return DefectSignature(
        speed=float(speed),
        load=load,
        frequencies=middle.frequencies,
        pass_frequency=float(n * cage_speed / (2 * np.pi)),
        time=time,
        stiffness_diagonal=diagonal,
        displacement=sweep.displacement,
        stiffness_harmonics=harmonic_amplitudes(diagonal, harmonics),
        displacement_harmonics=harmonic_amplitudes(sweep.displacement, harmonics),
        converged=sweep.all_converged,
        sweep=sweep,
    )
