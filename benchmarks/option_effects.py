"""What each modelling option (docs/model.md §12) changes on the b218 default case.

The case: b218 at 2000 rpm under the paper's load (Fx = Fy = 200 N, Fz = 1000 N),
with the bundled defect config/defects/fig14.yaml (a = 3 mm, theta_b = 4 deg,
H = 0.05 mm, centred at 270 deg). Ball 3 sits at azimuth 45 deg at cage angle 0,
so it crosses the defect centre at cage angle 225 deg; one passage is swept,
from 225 - (theta_b/2 + MARGIN_DEG) to 225 + (theta_b/2 + MARGIN_DEG).

For each option value (all others at their defaults) the table prints the mean
and the peak-to-peak, over that passage, of Kzz and of ball 3's inner contact
force Q_i, and their changes from the default. ``python benchmarks/option_effects.py``
(or ``./run bench``); ``--json`` prints the rows instead.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acbb_ros.model.bearing import load_bearing, read_yaml
from acbb_ros.model.defect import defect_from_mapping
from acbb_ros.model.options import ModelOptions
from acbb_ros.paths import config_dir
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import RPM

SPEED_RPM = 2000.0
PAPER_LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)
BALL = 3  # 1-based, as in the paper's figures
MARGIN_DEG = 0.5  # healthy cage angles swept on either side of the defect
STEP_DEG = 0.01  # resolves the 0.8 deg edge ramps of fig14 with ~80 steps each

# Every non-default value of every option of docs/model.md §12, one at a time.
VARIANTS = [
    ('default', {}),
    ('gyro_sign=0', {'gyro_sign': 0}),
    ('gyro_sign=-1', {'gyro_sign': -1}),
    ('include_zp=false', {'include_zp': False}),
    ('hertz=brewe_hamrock_1977', {'hertz': 'brewe_hamrock_1977'}),
    ('hertz=hamrock_brewe_1983', {'hertz': 'hamrock_brewe_1983'}),
    ('drop_law=concave_exact', {'drop_law': 'concave_exact'}),
    ('drop_law=curvature_gap', {'drop_law': 'curvature_gap'}),
    ('drop_direction=contact_normal', {'drop_direction': 'contact_normal'}),
]


def passage_cage_angles(bearing, defect, ball=BALL, margin_deg=MARGIN_DEG, step_deg=STEP_DEG):
    """Cage angles [rad] that carry ``ball`` across the defect, with healthy margins."""
    centre = math.degrees(defect.center_azimuth) - 360.0 * (ball - 1) / bearing.ball_count
    half = math.degrees(defect.angular_length) / 2 + margin_deg
    steps = int(round(2 * half / step_deg)) + 1
    return np.radians(np.linspace(centre - half, centre + half, steps))


def option_effects(bearing=None, defect=None, load=PAPER_LOAD, speed_rpm=SPEED_RPM, ball=BALL):
    """One row per variant: option name, statistics over the passage, convergence, time."""
    bearing = bearing or load_bearing('b218')
    if defect is None:
        path = config_dir() / 'defects' / 'fig14.yaml'
        defect = defect_from_mapping(read_yaml(path), source=str(path))
    cage = passage_cage_angles(bearing, defect, ball)
    rows = []
    for name, overrides in VARIANTS:
        model = BearingModel(bearing, defect, ModelOptions().with_overrides(overrides))
        started = time.perf_counter()
        sweep = model.sweep(load, speed_rpm * RPM, cage)
        elapsed = time.perf_counter() - started
        kzz = sweep.stiffness[:, 2, 2]
        force = sweep.force_inner[:, ball - 1]
        rows.append(
            {
                'option': name,
                'converged': sweep.all_converged,
                'steps': len(sweep),
                'seconds': elapsed,
                'kzz_mean': float(kzz.mean()),
                'kzz_p2p': float(np.ptp(kzz)),
                'qi_mean': float(force.mean()),
                'qi_p2p': float(np.ptp(force)),
                'drop_max': float(sweep.defect_drop[:, ball - 1].max()),
            }
        )
    return rows


def _change(value, reference):
    return 100.0 * (value / reference - 1.0)


def format_table(rows):
    base = rows[0]
    lines = [
        f'b218, {SPEED_RPM:.0f} rpm, Fx = Fy = {PAPER_LOAD.fx:g} N, Fz = {PAPER_LOAD.fz:g} N, '
        f'defect fig14; ball {BALL} passage, {base["steps"]} cage angles',
        f'{"option":31s} {"Kzz mean":>10s} {"d%":>7s} {"Kzz p2p":>9s} {"d%":>8s} '
        f'{"Qi mean":>8s} {"d%":>7s} {"Qi p2p":>7s} {"d%":>7s} {"h max":>7s} conv',
        f'{"":31s} {"[N/um]":>10s} {"":>7s} {"[N/um]":>9s} {"":>8s} {"[N]":>8s} {"":>7s} '
        f'{"[N]":>7s} {"":>7s} {"[um]":>7s}',
    ]
    for r in rows:
        lines.append(
            f'{r["option"]:31s} '
            f'{r["kzz_mean"] / 1e6:10.3f} {_change(r["kzz_mean"], base["kzz_mean"]):+7.2f} '
            f'{r["kzz_p2p"] / 1e6:9.3f} {_change(r["kzz_p2p"], base["kzz_p2p"]):+8.1f} '
            f'{r["qi_mean"]:8.2f} {_change(r["qi_mean"], base["qi_mean"]):+7.2f} '
            f'{r["qi_p2p"]:7.2f} {_change(r["qi_p2p"], base["qi_p2p"]):+7.1f} '
            f'{r["drop_max"] * 1e6:7.2f} {"yes" if r["converged"] else "NO"}'
        )
    lines.append('d% = change from the default row; p2p = max - min over the passage.')
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--json', action='store_true', help='print the rows as JSON')
    args = parser.parse_args(argv)
    rows = option_effects()
    print(json.dumps(rows, indent=1) if args.json else format_table(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
