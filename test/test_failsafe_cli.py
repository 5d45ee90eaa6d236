"""Hostile configuration files and command lines: refused quickly, with short messages."""

import time

import pytest

from acbb_ros.cli.demo import demo_main, foreign_output
from acbb_ros.cli.main import main
from acbb_ros.errors import ConfigError
from acbb_ros.model.bearing import MAX_CONFIG_BYTES, load_bearing, read_yaml

#: The longest error message accepted [characters]: a sentence, a path and an excerpt.
SHORT = 600
#: A refusal must not parse or expand anything [s of this process' CPU: other work on a
#: loaded 2-core machine does not count]; generous (the unfixed alias bomb took 49 s and 3.5 GB).
QUICK_S = 2.0

BOMB = (
    'a: &a ["x","x","x","x","x","x","x","x","x"]\n'
    + ''.join(
        f'{chr(98 + k)}: &{chr(98 + k)} [*{chr(97 + k)},*{chr(97 + k)},*{chr(97 + k)},'
        f'*{chr(97 + k)},*{chr(97 + k)},*{chr(97 + k)},*{chr(97 + k)},*{chr(97 + k)},'
        f'*{chr(97 + k)}]\n'
        for k in range(8)
    )
    + 'ball_count: *i\n'
)


def _refused(path, match):
    started = time.process_time()
    with pytest.raises(ConfigError, match=match) as info:
        load_bearing(str(path))
    assert time.process_time() - started < QUICK_S
    assert len(str(info.value)) < SHORT
    return str(info.value)


def test_an_alias_bomb_is_refused_without_expanding(tmp_path):
    path = tmp_path / 'bomb.yaml'
    path.write_text(BOMB)
    assert len(BOMB) < 1500  # a small file that would expand to 9^9 strings
    _refused(path, 'aliases')


def test_a_huge_file_is_refused_before_parsing(tmp_path):
    path = tmp_path / 'huge.yaml'
    with open(path, 'w') as stream:
        line = 'unknown_key_%07d: 1\n'
        for k in range(MAX_CONFIG_BYTES // 20 + 10):
            stream.write(line % k)
    _refused(path, 'larger than')


def test_a_huge_value_is_quoted_as_an_excerpt(tmp_path):
    path = tmp_path / 'long.yaml'
    from acbb_ros.paths import config_dir

    text = (config_dir() / 'bearings' / 'b218.yaml').read_text()
    path.write_text(
        text.replace('ball_count: 16', 'ball_count: [' + ', '.join(['7'] * 50000) + ']')
    )
    message = _refused(path, 'ball_count.*must be')
    assert '...' in message


def test_bad_yaml_message_is_short(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('ball_count: [' + 'x' * 100000 + '\n')
    with pytest.raises(ConfigError) as info:
        read_yaml(path)
    assert len(str(info.value)) < SHORT


def test_a_huge_name_is_not_a_path():
    with pytest.raises(ConfigError, match='not a name or a file path'):
        load_bearing('b' * 100000)


def test_negative_numbers_and_ranges_are_values(capsys):
    assert (
        main(['sweep', '--bearing', 'b218', '--fz', '1000', '--cage-angle-deg', '-10:10:3']) == 0
    )
    out = capsys.readouterr().out
    assert 'cage angle -10.000 .. 10.000 deg' in out
    assert main(['solve', '--bearing', 'b218', '--fz', '-1e12']) == 1
    err = capsys.readouterr().err
    assert '--fz' in err and 'beyond any ball bearing' in err and 'usage' not in err
    assert main(['solve', '--bearing', 'b218', '--fz', '1000', '--fx', '-200.0']) == 0


def test_sweep_refuses_what_memory_cannot_hold(capsys):
    started = time.perf_counter()
    rc = main(['sweep', '--bearing', 'b218', '--fz', '1000', '--cage-angle-deg', '0:1:1000000000'])
    assert rc == 1 and time.perf_counter() - started < QUICK_S
    assert '--cage-angle-deg' in capsys.readouterr().err


def test_sweep_warns_about_out_of_model_states(capsys):
    # A pure moment: the balls ride over the groove shoulder (inner contact angle < 0).
    rc = main(
        ['sweep', '--bearing', 'b218', '--fz', '100', '--mx', '200', '--cage-angle-deg', '0:10:3']
    )
    assert rc in (0, 2)  # 2: some step did not converge; the warning is about those that did
    err = capsys.readouterr().err
    assert 'WARNING' in err and 'outside what the model describes' in err


def test_demo_refuses_a_foreign_output(tmp_path, capsys):
    out = tmp_path / 'out'
    (out / 'bag').mkdir(parents=True)
    (out / 'bag' / 'precious.txt').write_text('not a bag')
    assert demo_main(['--out', str(out), '--duration', '1']) == 1
    assert 'is not a bag an earlier demo recorded' in capsys.readouterr().err
    assert (out / 'bag' / 'precious.txt').exists()
    other = tmp_path / 'other'
    other.mkdir()
    (other / 'notes.md').write_text('mine')
    assert demo_main(['--out', str(other), '--duration', '1']) == 1
    assert (other / 'notes.md').exists()


def test_demo_may_replace_its_own_output(tmp_path):
    out = tmp_path / 'out'
    (out / 'bag').mkdir(parents=True)
    (out / 'bag' / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    (out / 'monitor.log').write_text('')
    (out / 'demo.png').write_bytes(b'')
    assert foreign_output(out) is None
    assert foreign_output(tmp_path / 'missing') is None
