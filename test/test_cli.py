"""The ``acbb`` command line, run as a real subprocess, against its stable contract.

Contract (the issue): ``solve --json`` prints one object in SI units; ``sweep
--json`` prints {cage_angle, steps}; ``--csv`` writes one row per step;
``--plot`` writes a PNG. Bad input: exit code 1 and ``ERROR: ...`` naming the
bad key on stderr. A solve that does not converge prints its result with
``converged: false`` and exits with 2.

Every subprocess of this module is started at once by the ``runs`` fixture
(they are independent), so the module costs about the longest of them rather
than their sum. The finer validation paths run in-process through ``main``.
"""

import csv
import json
import math
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from acbb_ros.model.bearing import load_bearing, read_yaml
from acbb_ros.cli.main import EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_OK, main
from acbb_ros.model.defect import defect_from_mapping
from acbb_ros.model.options import ModelOptions
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import RPM

REPO = Path(__file__).resolve().parents[1]
FIG14 = REPO / 'config' / 'defects' / 'fig14.yaml'
PAPER_LOAD = ['--fx', '200', '--fy', '200', '--fz', '1000', '--speed-rpm', '2000']
SUBPROCESS_TIMEOUT_S = 120  # a cold solve takes well under a second; this only catches hangs

SOLVE_KEYS = {
    'converged',
    'iterations',
    'residual_norm',
    'displacement',
    'stiffness',
    'balls',
    'frequencies',
    'options',
}
BALL_KEYS = {
    'azimuth',
    'contact_angle_inner',
    'contact_angle_outer',
    'force_inner',
    'force_outer',
    'defect_drop',
}
DOF = ['x', 'y', 'z', 'theta_x', 'theta_y']

SOLVE_ARGS = [
    'solve',
    '--bearing',
    'b218',
    '--defect',
    str(FIG14),
    *PAPER_LOAD,
    '--mx',
    '5',
    '--my',
    '-3',
    '--cage-angle-deg',
    '225',
    '--option',
    'drop_law=concave_exact',
    '--json',
]
SWEEP_RANGE = (222.0, 228.0, 13)  # carries ball 3 over the fig14 defect (centre at 225 deg)
FILES_RANGE = (221.0, 229.0, 33)


def _environment():
    env = dict(os.environ)
    # Test this checkout even if an older copy of the package is installed.
    env['PYTHONPATH'] = os.pathsep.join([str(REPO)] + [p for p in [env.get('PYTHONPATH')] if p])
    return env


class Run:
    """One CLI subprocess, started at construction, collected on first use."""

    def __init__(self, args, cwd, command=None):
        self.args = args
        self._process = subprocess.Popen(
            (command or [sys.executable, '-m', 'acbb_ros.cli.main']) + list(args),
            cwd=cwd,
            env=_environment(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self._result = None

    def _collect(self):
        if self._result is None:
            try:
                out, err = self._process.communicate(timeout=SUBPROCESS_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self._process.kill()
                out, err = self._process.communicate()
            self._result = (self._process.returncode, out, err)
        return self._result

    @property
    def returncode(self):
        return self._collect()[0]

    @property
    def stdout(self):
        return self._collect()[1]

    @property
    def stderr(self):
        return self._collect()[2]

    def __repr__(self):
        return (
            f'acbb {" ".join(self.args)} -> {self.returncode}\n'
            f'stdout: {self.stdout[-2000:]}\n'
            f'stderr: {self.stderr}'
        )


def _reject_constant(name):
    raise ValueError(f'{name} is not JSON')


def strict_json(text):
    """Parse ``text`` as standard JSON: NaN and Infinity are not JSON."""
    return json.loads(text, parse_constant=_reject_constant)


BAD_DEFECT = (
    'center_azimuth_deg: 270\naxial_width_mm: 3.0\nangular_length_deg: 4.0\ndepth_mmm: 0.05\n'
)
BAD_BEARING = (
    (REPO / 'config' / 'bearings' / 'b218.yaml')
    .read_text()
    .replace('ball_diameter_mm', 'ball_diamater_mm')
)

# The contract's bad inputs, as real processes: name -> (arguments, the key the ERROR line names).
# More paths run in-process below (each process costs ~0.5 s, mostly its imports).
ERROR_CASES = {
    'unknown_bearing': (['solve', '--bearing', 'nosuch', '--json'], 'nosuch'),
    'bad_bearing_key': (['solve', '--bearing', 'bad_bearing.yaml', '--json'], 'ball_diamater_mm'),
    'bad_option': (
        ['solve', '--bearing', 'b218', '--option', 'gyro_sign=2', '--json'],
        'gyro_sign',
    ),
    'bad_sweep_range': (
        ['sweep', '--bearing', 'b218', '--cage-angle-deg', '0:10', '--json'],
        '--cage-angle-deg',
    ),
    'bad_defect_key': (
        ['solve', '--bearing', 'b218', '--defect', 'bad_defect.yaml', '--json'],
        'depth_mmm',
    ),
    'non_finite_load': (
        ['sweep', '--bearing', 'b218', '--fz', '-inf', '--cage-angle-deg', '0:1:2', '--json'],
        '--fz',
    ),
    # argparse's own errors exit with 1 here too (its default, 2, means "not converged").
    'unparsable_number': (['solve', '--bearing', 'b218', '--my', 'ten'], '--my'),
}


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    work = tmp_path_factory.mktemp('cli')
    (work / 'bad_defect.yaml').write_text(BAD_DEFECT)
    (work / 'bad_bearing.yaml').write_text(BAD_BEARING)
    started = {
        'solve_json': Run(SOLVE_ARGS, work),
        # Fz pulls the ring off the balls: no equilibrium exists.
        'not_converged': Run(
            [
                'solve',
                '--bearing',
                'b218',
                '--fz',
                '-500',
                '--fx',
                '100',
                '--speed-rpm',
                '2000',
                '--json',
            ],
            work,
        ),
        'sweep_json': Run(
            [
                'sweep',
                '--bearing',
                'b218',
                '--defect',
                str(FIG14),
                *PAPER_LOAD,
                '--cage-angle-deg',
                '{:g}:{:g}:{:d}'.format(*SWEEP_RANGE),
                '--json',
            ],
            work,
        ),
        'sweep_files': Run(
            [
                'sweep',
                '--bearing',
                'b218',
                '--defect',
                str(FIG14),
                *PAPER_LOAD,
                '--cage-angle-deg',
                '{:g}:{:g}:{:d}'.format(*FILES_RANGE),
                '--csv',
                'out.csv',
                '--plot',
                'figures/out.png',
            ],
            work,
        ),
    }
    started.update({name: Run(args, work) for name, (args, _key) in ERROR_CASES.items()})
    console = shutil.which('acbb')
    if console:
        started['console_script'] = Run(['solve', '--bearing', 'nosuch'], work, command=[console])
    yield work, started
    for run in started.values():
        run._collect()


def direct_model(options=None):
    return BearingModel(
        load_bearing('b218'), defect_from_mapping(read_yaml(FIG14)), options or ModelOptions()
    )


# --- solve --json --------------------------------------------------------------------------------


def test_solve_json_schema(runs):
    run = runs[1]['solve_json']
    assert run.returncode == EXIT_OK, run
    result = strict_json(run.stdout)
    assert SOLVE_KEYS <= set(result)
    assert result['converged'] is True
    assert isinstance(result['iterations'], int) and result['iterations'] >= 1
    assert isinstance(result['residual_norm'], float)
    assert list(result['displacement']) == DOF
    assert len(result['stiffness']) == 5 and all(len(row) == 5 for row in result['stiffness'])
    assert all(isinstance(v, float) for row in result['stiffness'] for v in row)
    assert len(result['balls']) == 16
    assert all(set(ball) == BALL_KEYS for ball in result['balls'])
    assert all(isinstance(v, float) for ball in result['balls'] for v in ball.values())
    assert set(result['frequencies']) == {'ftf', 'bpfo', 'bpfi', 'bsf'}
    assert result['options'] == dict(ModelOptions(drop_law='concave_exact').as_dict())


def test_solve_json_equals_the_model(runs):
    result = strict_json(runs[1]['solve_json'].stdout)
    s = direct_model(ModelOptions(drop_law='concave_exact')).solve(
        Load(200.0, 200.0, 1000.0, 5.0, -3.0), 2000 * RPM, math.radians(225)
    )
    assert s.converged
    # The same deterministic computation, printed with repr precision: equal to rounding.
    assert [result['displacement'][d] for d in DOF] == pytest.approx(
        s.displacement, rel=1e-12, abs=1e-18
    )
    assert np.array(result['stiffness']) == pytest.approx(s.stiffness, rel=1e-12)
    for name in BALL_KEYS:
        assert [ball[name] for ball in result['balls']] == pytest.approx(
            getattr(s, name), rel=1e-12, abs=1e-18
        )
    assert result['frequencies'] == pytest.approx(s.frequencies.as_dict(), rel=1e-12)
    assert result['iterations'] == s.iterations


def test_solve_json_units(b218, runs):
    """SI throughout, checked from the printed numbers alone (docs/model.md §2, §6, eq. 22)."""
    result = strict_json(runs[1]['solve_json'].stdout)
    balls = result['balls']
    azimuth = np.array([b['azimuth'] for b in balls])
    alpha_i = np.array([b['contact_angle_inner'] for b in balls])
    q_i = np.array([b['force_inner'] for b in balls])
    drop = np.array([b['defect_drop'] for b in balls])
    # Radians, ball 1 first: ball 1 at the cage angle, then one pitch (2 pi / N) apart.
    assert azimuth[0] == pytest.approx(math.radians(225), rel=1e-15)
    assert np.diff(azimuth) == pytest.approx(np.full(15, 2 * math.pi / 16), rel=1e-12)
    assert np.all((0 < alpha_i) & (alpha_i < math.pi / 2))
    # Metres: ball 3 sits at 270 deg, on the 50 um (0.05 mm) platform of the fig14 defect.
    assert drop[2] == pytest.approx(5e-5, rel=1e-12)
    assert np.all(np.delete(drop, 2) == 0)
    # Ring force and moment balance (eq. 22) in N and N m, with rp and zp in metres:
    # the printed SI forces and angles carry exactly the commanded load.
    b = b218
    rp, zp = b.inner_groove_locus_radius, b.inner_groove_locus_offset
    lever = q_i * (rp * np.sin(alpha_i) - zp * np.cos(alpha_i))
    carried = [
        np.sum(q_i * np.cos(alpha_i) * np.cos(azimuth)),
        np.sum(q_i * np.cos(alpha_i) * np.sin(azimuth)),
        np.sum(q_i * np.sin(alpha_i)),
        np.sum(lever * np.sin(azimuth)),
        -np.sum(lever * np.cos(azimuth)),
    ]
    # Solver tolerance 1e-6 N (N m); the printed numbers add ~1e-13 relative rounding.
    assert carried == pytest.approx([200.0, 200.0, 1000.0, 5.0, -3.0], abs=1e-5)
    assert result['residual_norm'] <= 1e-5
    # Displacements: tens of microns and about a milliradian (docs/model.md §7 note), in m and rad.
    d = result['displacement']
    assert 1e-5 < math.hypot(d['x'], d['y']) < 1e-3
    assert 1e-4 < math.hypot(d['theta_x'], d['theta_y']) < 1e-2
    # Stiffness: N/m (b218 at speed: ~5e7) and N m/rad (~1e5).
    k = np.array(result['stiffness'])
    assert np.all((1e7 < np.diag(k)[:3]) & (np.diag(k)[:3] < 1e9))
    assert np.all((1e4 < np.diag(k)[3:]) & (np.diag(k)[3:] < 1e7))
    # Hz at 2000 rpm (§6): BPFO = N fr/2 (1 - D cos(alpha)/Dm), alpha the reported
    # loaded angle.
    fr = 2000 / 60
    gamma = b.ball_diameter * math.cos(result['loaded_contact_angle']) / b.pitch_diameter
    f = result['frequencies']
    assert f['bpfo'] == pytest.approx(16 * fr / 2 * (1 - gamma), rel=1e-12)
    assert f['ftf'] == pytest.approx(f['bpfo'] / 16, rel=1e-12)
    assert f['bpfi'] == pytest.approx(16 * fr / 2 * (1 + gamma), rel=1e-12)
    # ... close to the nominal-angle values of §6 (230.42 Hz); the loaded angle differs
    # by ~2 deg.
    assert f['bpfo'] == pytest.approx(230.42, rel=0.01)


# --- exit codes ----------------------------------------------------------------------------------


@pytest.mark.parametrize('case', sorted(ERROR_CASES))
def test_bad_input_exits_1_naming_the_key(runs, case):
    run = runs[1][case]
    key = ERROR_CASES[case][1]
    assert run.returncode == EXIT_BAD_INPUT, run
    assert run.stdout == ''
    assert 'Traceback' not in run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith('ERROR: ')]
    assert len(errors) == 1, run
    assert key in errors[0], run


def test_console_script(runs):
    if 'console_script' not in runs[1]:
        pytest.skip('no acbb console script on PATH')
    run = runs[1]['console_script']
    assert run.returncode == EXIT_BAD_INPUT, run
    assert run.stderr.startswith('ERROR: bearing:')


def test_not_converged_prints_result_and_exits_2(runs):
    run = runs[1]['not_converged']
    assert run.returncode == EXIT_NOT_CONVERGED, run
    assert 'ERROR' not in run.stderr
    result = strict_json(run.stdout)  # still a complete, valid JSON result
    assert SOLVE_KEYS <= set(result)
    assert result['converged'] is False
    assert result['iterations'] >= 1
    assert len(result['balls']) == 16


# --- sweep ---------------------------------------------------------------------------------------


def test_sweep_json_structure(runs):
    run = runs[1]['sweep_json']
    assert run.returncode == EXIT_OK, run
    result = strict_json(run.stdout)
    start, stop, steps = SWEEP_RANGE
    cage = np.radians(np.linspace(start, stop, steps))
    assert {'cage_angle', 'steps'} <= set(result)
    assert result['cage_angle'] == pytest.approx(cage, rel=1e-15)
    assert len(result['steps']) == steps
    for step in result['steps']:
        assert SOLVE_KEYS <= set(step)
        assert step['converged'] is True
        assert len(step['balls']) == 16 and set(step['balls'][0]) == BALL_KEYS
    # Step i is the state at cage angle i, equal to the model's own sweep.
    sweep = direct_model().sweep(Load(200.0, 200.0, 1000.0), 2000 * RPM, cage)
    assert [s['balls'][2]['force_inner'] for s in result['steps']] == pytest.approx(
        sweep.force_inner[:, 2], rel=1e-12
    )
    assert [s['balls'][0]['azimuth'] for s in result['steps']] == pytest.approx(cage, rel=1e-15)
    assert [s['stiffness'][2][2] for s in result['steps']] == pytest.approx(
        sweep.stiffness[:, 2, 2], rel=1e-12
    )
    # Ball 3 crosses the defect in this range and only in its middle.
    drop = np.array([s['balls'][2]['defect_drop'] for s in result['steps']])
    assert drop[0] == drop[-1] == 0 and drop.max() == pytest.approx(5e-5, rel=1e-12)


def test_sweep_csv_one_row_per_step(runs):
    work, started = runs
    run = started['sweep_files']
    assert run.returncode == EXIT_OK, run
    assert 'wrote out.csv' in run.stdout
    with open(work / 'out.csv', newline='') as handle:
        rows = list(csv.DictReader(handle))
    start, stop, steps = FILES_RANGE
    cage = np.radians(np.linspace(start, stop, steps))
    assert len(rows) == steps
    header = list(rows[0])
    for column in (
        'cage_angle',
        'time',
        'converged',
        'iterations',
        'residual_norm',
        'displacement_x',
        'displacement_theta_y',
        'stiffness_zz',
        'ball1_azimuth',
        'ball3_force_inner',
        'ball16_defect_drop',
    ):
        assert column in header
    assert len(header) == 5 + 5 + 5 + 16 * 6
    table = {
        name: np.array([float(row[name]) for row in rows]) for name in header
    }  # every cell a number
    assert table['cage_angle'] == pytest.approx(cage, rel=1e-15)
    assert np.all(table['converged'] == 1)
    sweep = direct_model().sweep(Load(200.0, 200.0, 1000.0), 2000 * RPM, cage)
    # repr() of every float: the CSV holds the exact numbers.
    assert table['ball3_force_inner'] == pytest.approx(sweep.force_inner[:, 2], rel=1e-12)
    assert table['stiffness_zz'] == pytest.approx(sweep.stiffness[:, 2, 2], rel=1e-12)
    assert table['time'] == pytest.approx(sweep.time, rel=1e-12)
    assert table['ball3_defect_drop'].max() == pytest.approx(5e-5, rel=1e-12)


def test_sweep_plot_writes_a_png(runs):
    work, started = runs
    run = started['sweep_files']
    assert run.returncode == EXIT_OK, run
    path = work / 'figures' / 'out.png'  # the folder is created
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    assert len(data) > 10_000
    assert data[12:16] == b'IHDR'
    width, height = struct.unpack('>II', data[16:24])
    assert width > 500 and height > 500


# --- finer validation paths, in-process (the same main(argv) the console script calls) -----------


@pytest.mark.parametrize(
    'text',
    [
        '0:10',
        '0:10:5:3',
        'a:b:3',
        '0:10:2.5',
        '0:10:-1',
        'nan:10:3',
        '0:inf:3',
        '',
        '::',
        '0:10:x',
    ],
)
def test_sweep_range_errors(capsys, text):
    assert main(['sweep', '--bearing', 'b218', '--cage-angle-deg', text]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith('ERROR: --cage-angle-deg:')


@pytest.mark.parametrize(
    'argv, key',
    [
        (['solve', '--bearing', 'b218', '--fx', 'nan'], '--fx'),
        (['solve', '--bearing', 'b218', '--defect', 'no_such_defect.yaml'], 'defect'),
        (
            ['sweep', '--bearing', 'b218', '--cage-angle-deg', '0:1:2', '--option', 'gyro=1'],
            'gyro',
        ),
        (['solve', '--fz', '1000'], '--bearing'),
        (['solve', '--bearing', 'b218', '--cage-angle-deg', 'nan'], '--cage-angle-deg'),
        (['solve', '--bearing', 'b218', '--speed-rpm', 'inf'], '--speed-rpm'),
        (['solve', '--bearing', 'b218', '--mx', 'nan'], '--mx'),
        (['solve', '--bearing', 'b218', '--option', 'include_zp'], '--option'),
        (['solve', '--bearing', 'b218', '--option', 'include_zp=perhaps'], 'include_zp'),
        (['solve', '--bearing', 'b218', '--option', 'hertz=elliptic'], 'hertz'),
        (['sweep', '--bearing', 'b218', '--cage-angle-deg', '0:1:2', '--ball', '0'], '--ball'),
        (['sweep', '--bearing', 'b218', '--cage-angle-deg', '0:1:2', '--ball', '17'], '--ball'),
        (
            [
                'sweep',
                '--bearing',
                'b218',
                '--cage-angle-deg',
                '0:1:2',
                '--json',
                '--csv',
                'x.csv',
            ],
            '--csv',
        ),
        (['sweep', '--bearing', 'b218'], '--cage-angle-deg'),
        (['solve', '--bearing', 'b218', '--no-such-flag'], '--no-such-flag'),
        (['frobnicate'], 'frobnicate'),
        ([], 'command'),
    ],
)
def test_usage_and_value_errors(capsys, argv, key, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith('ERROR: ')]
    assert len(errors) == 1 and key in errors[0], err


def test_unwritable_outputs_are_bad_input(capsys, tmp_path):
    base = ['sweep', '--bearing', 'b218', '--cage-angle-deg', '0:1:2']
    assert main(base + ['--csv', str(tmp_path / 'missing' / 'out.csv')]) == EXIT_BAD_INPUT
    assert capsys.readouterr().err.startswith('ERROR: --csv:')
    assert main(base + ['--plot', str(tmp_path / 'out.unknownformat')]) == EXIT_BAD_INPUT
    assert capsys.readouterr().err.startswith('ERROR: --plot:')


def test_help_returns_0(capsys):
    # main(argv) -> int returns the exit code for --help too (console_main exits with it).
    assert main(['solve', '--help']) == EXIT_OK
    assert '--cage-angle-deg' in capsys.readouterr().out
