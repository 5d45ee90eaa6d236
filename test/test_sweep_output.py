"""Fast forms of a sweep: ``sweep_json`` carries the dict form's values; ``--npz`` round-trips."""

import json
import math

import numpy as np

from acbb_ros.cli.main import main
from acbb_ros.model.results import NPZ_ARRAYS, sweep_json, sweep_to_dict, write_sweep_npz
from acbb_ros.model.solver import Load
from acbb_ros.units import RPM


def same_json(text, data):
    """``text`` is JSON of exactly the values of ``data`` (keys and their order included).

    ``sweep_json`` formats floats with orjson: shortest round-trip like ``repr``,
    but its text may differ (``1e-7`` for ``1e-07``), so the text is compared
    after parsing: parsed again and written by ``json``, it must be
    ``json.dumps(data)`` character for character (this also compares NaN, which
    ``==`` cannot).
    """
    return json.dumps(json.loads(text)) == json.dumps(data)


def test_sweep_json_differs_from_json_dumps_only_in_float_text():
    # The one difference: a float's spelling. Small values are where orjson and repr part.
    assert same_json('[1e-7, 0.00001, -0.0]', [1e-07, 1e-05, -0.0])
    assert not same_json('[1e-7]', [1.0000000000000002e-07])  # one ulp apart: caught


def test_sweep_json_is_the_text_of_the_dict_form(b218_fig14_model, paper_load):
    # Cage angles across the defect: drops, contacts leaving and rejoining.
    sweep = b218_fig14_model.sweep(paper_load, 2000 * RPM, np.radians(np.linspace(0, 40, 60)))
    assert same_json(sweep_json(sweep), sweep_to_dict(sweep))


def test_sweep_json_with_non_finite_values(b218_model):
    # At zero speed the time is NaN (null in JSON); an impossible load does not converge and
    # its residual and stiffness may be non-finite: the two forms must still agree.
    sweep = b218_model.sweep(Load(fz=1.0e9), 0.0, np.radians([0.0, 5.0]))
    assert not np.isfinite(sweep.time).any()
    text = sweep_json(sweep)
    assert same_json(text, sweep_to_dict(sweep))
    assert json.loads(text)['time'] == [None, None]


def test_sweep_json_with_free_dofs():
    # A deep-groove bearing without load and clearance to spare: every ring DOF is free
    # (pinned, listed in free_dofs), which the text must carry as the dict form does.
    from acbb_ros.model.bearing import load_bearing
    from acbb_ros.model.solver import BearingModel

    model = BearingModel(load_bearing('6205'))
    sweep = model.sweep(Load(), 1500 * RPM, np.radians(np.linspace(0, 20, 8)))
    assert np.asarray(sweep.free_dofs).any()
    assert same_json(sweep_json(sweep), sweep_to_dict(sweep))


def test_npz_round_trip(b218_fig14_model, paper_load, tmp_path):
    sweep = b218_fig14_model.sweep(paper_load, 1500 * RPM, np.radians(np.linspace(0, 20, 30)))
    path = tmp_path / 'sweep.npz'
    write_sweep_npz(sweep, path)
    with np.load(path) as data:
        for name in NPZ_ARRAYS:
            np.testing.assert_array_equal(data[name], getattr(sweep, name), err_msg=name)
        np.testing.assert_array_equal(data['loads'][0], paper_load.vector)
        assert json.loads(str(data['options'])) == sweep.options.as_dict()
        assert tuple(data['dof_names']) == ('x', 'y', 'z', 'theta_x', 'theta_y')
        assert data['status'].tolist() == [status.value for status in sweep.status]
        assert data['status_message'].tolist() == list(sweep.status_message)
        np.testing.assert_array_equal(data['free_dofs'], sweep.free_dofs)


def test_cli_npz_and_json_agree(tmp_path, capsys):
    path = tmp_path / 'out.npz'
    argv = ['sweep', '--bearing', 'b218', '--defect', 'fig14', '--fx', '200', '--fz', '1000']
    argv += ['--speed-rpm', '2000', '--cage-angle-deg', '0:30:25']
    assert main([*argv, '--json', '--npz', str(path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    with np.load(path) as data:
        assert data['cage_angle'].tolist() == printed['cage_angle']
        forces = [[b['force_outer'] for b in step['balls']] for step in printed['steps']]
        np.testing.assert_array_equal(data['force_outer'], forces)
    assert math.isclose(printed['steps'][0]['speed'], 2000 * RPM)
