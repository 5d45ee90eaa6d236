"""Results in plain data: the JSON and CSV forms of solutions and sweeps (SI units)."""

import csv

import numpy as np

from acbb_ros.model.solver import DOF_NAMES


def solution_to_dict(solution):
    """Return the ``acbb solve --json`` object (SI: m, rad, N, N/m, N m/rad, Hz)."""
    balls = [
        {
            'azimuth': float(solution.azimuth[j]),
            'contact_angle_inner': float(solution.contact_angle_inner[j]),
            'contact_angle_outer': float(solution.contact_angle_outer[j]),
            'force_inner': float(solution.force_inner[j]),
            'force_outer': float(solution.force_outer[j]),
            'defect_drop': float(solution.defect_drop[j]),
        }
        for j in range(len(solution.azimuth))
    ]
    return {
        'converged': bool(solution.converged),
        'status': solution.status.value,
        'status_message': solution.status_message,
        'free_dofs': list(solution.free_dofs),
        'iterations': int(solution.iterations),
        'residual_norm': _finite_or_none(solution.residual_norm),
        'displacement': dict(zip(DOF_NAMES, map(float, solution.displacement), strict=True)),
        'stiffness': [[_finite_or_none(v) for v in row] for row in solution.stiffness],
        'balls': balls,
        'frequencies': solution.frequencies.as_dict(),
        'loaded_contact_angle': float(solution.loaded_contact_angle),
        'cage_angle': float(solution.cage_angle),
        'speed': solution.speed,
        'load': solution.load.as_dict(),
        'options': solution.options.as_dict(),
    }


def sweep_to_dict(sweep):
    return {
        'cage_angle': [float(a) for a in sweep.cage_angle],
        'time': [_finite_or_none(t) for t in sweep.time],
        'steps': [solution_to_dict(sweep.step(i)) for i in range(len(sweep))],
    }


def _finite_or_none(value):
    value = float(value)
    return value if np.isfinite(value) else None  # JSON has no NaN


def write_sweep_csv(sweep, path):
    """One row per step: state, diagonal stiffness, then per-ball columns (ball numbers from 1)."""
    n = sweep.azimuth.shape[1]
    per_ball = (
        'azimuth',
        'contact_angle_inner',
        'contact_angle_outer',
        'force_inner',
        'force_outer',
        'defect_drop',
    )
    header = (
        ['cage_angle', 'time', 'converged', 'iterations', 'residual_norm']
        + [f'displacement_{d}' for d in DOF_NAMES]
        + [f'stiffness_{d}{d}' for d in DOF_NAMES]
        + [f'ball{j + 1}_{name}' for j in range(n) for name in per_ball]
    )
    diagonal = np.diagonal(sweep.stiffness, axis1=1, axis2=2)
    stacked = np.stack([getattr(sweep, name) for name in per_ball], -1).reshape(len(sweep), -1)
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for i in range(len(sweep)):
            writer.writerow(
                [
                    repr(float(sweep.cage_angle[i])),
                    repr(float(sweep.time[i])),
                    int(sweep.converged[i]),
                    int(sweep.iterations[i]),
                    repr(float(sweep.residual_norm[i])),
                ]
                + [repr(float(v)) for v in sweep.displacement[i]]
                + [repr(float(v)) for v in diagonal[i]]
                + [repr(float(v)) for v in stacked[i]]
            )
