"""Each ``acbb`` subcommand imports only what it needs (issue 11: start-up is part of its speed).

Every check runs the real command in a fresh interpreter and then looks at
``sys.modules``: matplotlib (~0.4 s of imports) only once a figure is drawn,
and no scipy at all (~0.8 s for scipy.fft, .signal, .linalg and what they pull
in): not even the diagnosis needs it (acbb_ros/diagnosis/numerics.py); no
process pool for one bag. The replay's report is watched from inside: the check
wraps ``engine.write_report`` to note what was imported when the report began,
so an import of matplotlib anywhere before it (cli, engine, report module,
plotting module) fails the test.
"""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from acbb_ros.sim.sample_bags import synthesize_rig_bag

REPO = Path(__file__).resolve().parents[1]
SUBPROCESS_TIMEOUT_S = 180  # a 2 s replay takes a few seconds; this only catches hangs
MODEL = ['--bearing', 'b218', '--defect', 'fig14', '--fx', '200', '--fy', '200', '--fz', '1000']
#: concurrent.futures.process (with multiprocessing, ~0.01 s): only a replay of several
#: bags in parallel (--jobs) needs worker processes.
WATCHED = ('matplotlib', 'scipy', 'rclpy', 'concurrent.futures.process')

# Runs ``acbb`` (main(argv)) in this interpreter, then prints which watched
# modules were loaded: {'code': ..., 'loaded': [...], 'at_report': [...] or None}.
HARNESS = textwrap.dedent(
    """
    import contextlib, io, json, sys
    argv, watched = json.loads(sys.argv[1]), json.loads(sys.argv[2])
    loaded = lambda: sorted(m for m in watched if m in sys.modules)
    at_report = None
    if argv[0] == 'replay':
        import acbb_ros.replay.engine as engine

        original = engine.write_report

        def write_report(result, replayer):
            global at_report
            at_report = loaded()
            return original(result, replayer)

        engine.write_report = write_report
    from acbb_ros.cli.main import main

    with contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    print(json.dumps({'code': code, 'loaded': loaded(), 'at_report': at_report}))
    """
)


def run_acbb(argv):
    """Run ``acbb argv`` in a fresh interpreter; return its code and the watched modules."""
    result = subprocess.run(
        [sys.executable, '-c', HARNESS, json.dumps([str(a) for a in argv]), json.dumps(WATCHED)],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
        cwd=REPO,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """2 s of rig inputs with and without the vibration topic."""
    root = tmp_path_factory.mktemp('import-bags')
    synthesize_rig_bag(root / 'rig', {'seed': 5}, duration_s=2.0)
    synthesize_rig_bag(root / 'quiet', {'seed': 5}, duration_s=2.0, vibration=False)
    return root


@pytest.mark.parametrize(
    'argv',
    [
        ['solve', *MODEL, '--speed-rpm', '2000', '--json'],
        ['solve', *MODEL],
        ['sweep', *MODEL, '--speed-rpm', '2000', '--cage-angle-deg', '0:36:50', '--json'],
        ['sweep', *MODEL, '--speed-rpm', '2000', '--cage-angle-deg', '0:36:50'],
    ],
    ids=['solve-json', 'solve-text', 'sweep-json', 'sweep-text'],
)
def test_solve_and_sweep_import_no_plotting_and_no_signal_processing(argv):
    run = run_acbb(argv)
    assert run['code'] == 0
    assert run['loaded'] == [], run


def test_sweep_files_import_no_plotting(tmp_path):
    run = run_acbb(
        ['sweep', *MODEL, '--speed-rpm', '2000', '--cage-angle-deg', '0:36:20']
        + ['--csv', tmp_path / 's.csv', '--npz', tmp_path / 's.npz']
    )
    assert run['code'] == 0 and run['loaded'] == [], run
    assert (tmp_path / 's.csv').stat().st_size > 0 and (tmp_path / 's.npz').stat().st_size > 0


def test_sweep_plot_imports_matplotlib_but_no_signal_processing(tmp_path):
    # The other side of the check above: the harness does see matplotlib once it is used.
    run = run_acbb(
        ['sweep', *MODEL, '--speed-rpm', '2000', '--cage-angle-deg', '0:36:20']
        + ['--plot', tmp_path / 's.png']
    )
    assert run['code'] == 0 and run['loaded'] == ['matplotlib'], run
    assert (tmp_path / 's.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_replay_imports_matplotlib_only_when_the_report_is_drawn(bags, tmp_path):
    run = run_acbb(['replay', bags / 'rig', '--out', tmp_path, '--no-progress'])
    assert run['code'] == 0
    # The diagnosis ran before the report (its spectrum is envelope.png) without scipy,
    # matplotlib not yet ...
    assert run['at_report'] == [], run
    # ... and the report drew its figures with it.
    assert run['loaded'] == ['matplotlib'], run
    for figure in ('inputs.png', 'sweep.png', 'envelope.png'):
        assert (tmp_path / 'rig' / figure).stat().st_size > 0


def test_replay_without_report_never_imports_matplotlib(bags, tmp_path):
    run = run_acbb(['replay', bags / 'rig', '--out', tmp_path, '--no-progress', '--no-report'])
    assert run['code'] == 0 and run['at_report'] is None
    assert run['loaded'] == [], run
    assert not list((tmp_path / 'rig').glob('*.png'))


def test_every_diagnosis_path_runs_without_scipy():
    # The band-pass (a kurtogram band), order tracking (a speed ramp) and the defect-size
    # estimate (Toeplitz solve, root finding) in a fresh interpreter: none imports scipy.
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        from acbb_ros.diagnosis import fault
        fs, n = 20000.0, 40000
        t = np.arange(n) / fs
        x = np.random.default_rng(2).normal(size=n)
        x[:: 97] += 8.0  # impulses: a kurtogram band and a size estimate to make
        fault.band_pass(x, fs, (2000.0, 6000.0))
        fault.order_track(x, fs, 2 * np.pi * (20.0 + 10.0 * t))
        fault.prediction_residual(x)
        model = lambda theta, speed: theta / speed
        fault._invert_size_map(model, 0.01, 0.001, 1.0)
        fault._smallest_size_note(model, fs, 1.0)
        print(sorted(m for m in sys.modules if m == 'scipy' or m.startswith('scipy.')))
        """
    )
    result = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '[]', result.stdout


def test_replay_without_vibration_imports_no_signal_processing(bags, tmp_path):
    # No vibration topic: no diagnosis; neither the replay nor its report needs scipy.
    run = run_acbb(['replay', bags / 'quiet', '--out', tmp_path, '--no-progress'])
    assert run['code'] == 0
    assert run['at_report'] == [] and run['loaded'] == ['matplotlib'], run
    assert (tmp_path / 'quiet' / 'sweep.png').stat().st_size > 0
