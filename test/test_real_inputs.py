"""Real plants' inputs without ROS: empty frame_id, static load, JointState speed, Float32 data.

Also the sample rate measured in the bag, and a replay that says when most
inputs were rejected or most cycles failed.

Bags are written with the package's MCAP writer and replayed for real; the
core is driven directly for the per-message rules.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from acbb_ros.bag.cdr import _header, typestore
from acbb_ros.bag.writer import OFFLINE_CHUNK_SIZE, BagRecorder
from acbb_ros.cli.replay import replay_main
from acbb_ros.errors import ConfigError
from acbb_ros.monitor.core import MonitorCore
from acbb_ros.monitor.settings import check_settings, static_load_settings
from acbb_ros.replay.engine import replay_bag
from acbb_ros.replay.fleet import replay_many
from acbb_ros.replay.settings import replay_settings
from acbb_ros.sim.sample_bags import SAMPLE_EPOCH_NS, synthesize_rig_bag
from acbb_ros.units import RPM

PAPER_LOAD = ((200.0, 200.0, 1000.0), (0.0, 0.0, 0.0))
SPEED = 2000 * RPM
MS = 1_000_000


# --------------------------------------------------------------------------
# The core's rules


def test_empty_frame_id_is_the_bearing_frame_counted_and_noticed_once():
    core = MonitorCore({})
    for k in range(3):
        assert core.on_load('', *PAPER_LOAD, k * 10 * MS) is None
    assert core.counters.empty_frame_loads == 3
    assert core.counters.rejected['load'] == 0
    notices = core.take_notices()
    assert len(notices) == 1 and "empty header.frame_id: taken as 'bearing'" in notices[0]
    assert core.take_notices() == []  # once
    core.on_speed(SPEED, 30 * MS)
    assert core.cycle(30 * MS).records is not None
    values = core.statuses(30 * MS)[0].values
    assert values['loads_empty_frame_id'] == 3 and values['load_source'] == 'topic'


def test_empty_frame_id_rejected_when_not_accepted_other_frames_always():
    core = MonitorCore({'accept_empty_frame_id': False})
    reason = core.on_load('', *PAPER_LOAD, 0)
    assert reason == "frame_id '' is not 'bearing' (accept_empty_frame_id is false)"
    default = MonitorCore({})
    assert default.on_load('map', *PAPER_LOAD, 0) == "frame_id 'map' is not 'bearing'"
    assert default.counters.rejected['load'] == 1 and default.counters.empty_frame_loads == 0


def test_static_load_needs_no_load_messages():
    values = {'cycle_trigger': 'timer', **static_load_settings('200,200,1000')}
    core = MonitorCore(values)
    core.on_speed(SPEED, 0)
    result = core.cycle(10 * MS)
    assert result.state == 'ok' and result.records is not None
    assert (result.solution.load.fx, result.solution.load.fz) == (200.0, 1000.0)
    # Still fresh long after: it is given, not measured.
    core.on_speed(SPEED, 10_000 * MS)
    assert core.cycle(10_000 * MS).state == 'ok'
    inputs = core.statuses(10_000 * MS)[0]
    assert inputs.values['load_source'] == (
        'static Fx 200 N, Fy 200 N, Fz 1000 N, Mx 0 N m, My 0 N m'
    )
    # A load message is ignored, said once.
    assert core.on_load('bearing', (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 10_001 * MS) is None
    assert core.load[0].fx == 200.0
    assert 'load messages are ignored' in core.take_notices()[0]
    # Switched off at run time: the load topic's again, nothing until its first message.
    model, settings = core.reconfigure({**core.values, 'static_load.enabled': False})
    core.apply(model, settings)
    assert core.cycle(10_002 * MS).state == 'missing'
    assert core.on_load('bearing', *PAPER_LOAD, 10_003 * MS) is None
    assert core.cycle(10_003 * MS).state == 'ok'


def test_static_load_settings_are_checked():
    assert static_load_settings('1,2,3,4,5') == {
        'static_load.enabled': True,
        'static_load.force_x_n': 1.0,
        'static_load.force_y_n': 2.0,
        'static_load.force_z_n': 3.0,
        'static_load.moment_x_nm': 4.0,
        'static_load.moment_y_nm': 5.0,
    }
    for bad in ('1,2', '1,2,3,4', 'a,b,c', '1,2,nan'):
        with pytest.raises(ConfigError, match='--static-load'):
            static_load_settings(bad)
    with pytest.raises(ConfigError) as info:
        check_settings({'cycle_trigger': 'load', 'static_load.enabled': True})
    assert info.value.key == 'cycle_trigger'
    # The load topic's own rule: an angular-contact bearing needs thrust.
    with pytest.raises(ConfigError) as info:
        MonitorCore({'cycle_trigger': 'timer', **static_load_settings('200,0,0')})
    assert info.value.key == 'static_load.force_z_n'


def test_joint_state_speed():
    core = MonitorCore({'speed_joint': 'spindle'})
    assert core.on_joint_state(['arm', 'spindle'], [0.5, SPEED], 0) is None
    assert core.speed == (SPEED, 0)
    # Another controller's message: skipped, counted, noticed once; the speed stands.
    assert core.on_joint_state(['arm'], [0.1], 1) is None
    assert core.on_joint_state(['arm'], [0.1], 2) is None
    assert core.counters.skipped_joint_states == 2 and core.speed == (SPEED, 0)
    notices = core.take_notices()
    assert len(notices) == 1 and "without the joint 'spindle'" in notices[0]
    reason = core.on_joint_state(['spindle'], [], 3)
    assert 'no velocity' in reason and core.counters.rejected['speed'] == 1
    assert core.on_joint_state(['spindle'], [1e9], 4).startswith('|speed|')  # the speed limit
    unnamed = MonitorCore({})
    assert 'needs the setting speed_joint' in unnamed.on_joint_state(['spindle'], [1.0], 0)


# --------------------------------------------------------------------------
# Bags of real plants


def _write_bag(
    path,
    *,
    duration_s=2.0,
    speed='float64',
    load_frame='bearing',
    vibration='float64',
    rate=10_000.0,
    block=500,
):
    """Speed and load at 100 Hz, vibration blocks of ``block`` samples (a 1 kHz tone)."""
    ts = typestore()
    T = ts.types
    types = {}
    types['/speed' if speed == 'float64' else '/joint_states'] = (
        'std_msgs/msg/Float64' if speed == 'float64' else 'sensor_msgs/msg/JointState'
    )
    if load_frame is not None:
        types['/load'] = 'geometry_msgs/msg/WrenchStamped'
    if vibration:
        types['/vibration'] = f'std_msgs/msg/{vibration.capitalize()}MultiArray'
    vector3 = T['geometry_msgs/msg/Vector3']
    messages = []
    for k in range(int(duration_s * 100) + 1):
        t = SAMPLE_EPOCH_NS + k * 10 * MS
        if speed == 'float64':
            messages.append((t, '/speed', T['std_msgs/msg/Float64'](data=SPEED)))
        else:
            messages.append(
                (
                    t,
                    '/joint_states',
                    T['sensor_msgs/msg/JointState'](
                        header=_header(ts, t, ''),
                        name=['arm', 'spindle'],
                        position=np.zeros(2),
                        velocity=np.array([0.3, SPEED]),
                        effort=np.zeros(0),
                    ),
                )
            )
        if load_frame is not None:
            wrench = T['geometry_msgs/msg/Wrench'](
                force=vector3(x=200.0, y=200.0, z=1000.0), torque=vector3(x=0.0, y=0.0, z=0.0)
            )
            messages.append(
                (
                    t,
                    '/load',
                    T['geometry_msgs/msg/WrenchStamped'](
                        header=_header(ts, t, load_frame), wrench=wrench
                    ),
                )
            )
    if vibration:
        dtype = np.float32 if vibration == 'float32' else np.float64
        for i in range(int(duration_s * rate / block)):
            n = np.arange(i * block, (i + 1) * block)
            data = np.sin(2 * math.pi * 1000.0 * n / rate).astype(dtype)
            layout = T['std_msgs/msg/MultiArrayLayout'](
                dim=[
                    T['std_msgs/msg/MultiArrayDimension'](
                        label='samples', size=block, stride=block
                    )
                ],
                data_offset=0,
            )
            msgtype = types['/vibration']
            messages.append(
                (
                    SAMPLE_EPOCH_NS + int(round((i + 1) * block * 1e9 / rate)),
                    '/vibration',
                    T[msgtype](layout=layout, data=data),
                )
            )
    messages.sort(key=lambda m: m[0])
    recorder = BagRecorder(
        Path(path),
        types,
        chunk_size=OFFLINE_CHUNK_SIZE,
        flush_interval_s=None,
        background_flush=False,
    )
    try:
        for t, topic, msg in messages:
            recorder.write(topic, ts.serialize_cdr(msg, types[topic]), t)
    finally:
        recorder.close()
    return path


def test_replay_of_a_plant_bag_joint_states_float32_empty_frames(tmp_path):
    bag = _write_bag(tmp_path / 'plant', speed='joint', load_frame='', vibration='float32')
    result = replay_bag(bag, tmp_path / 'out', replay_settings(options=['speed_joint=spindle']))
    assert result.ok, result.trouble
    assert result.topics['speed'] == '/joint_states'
    assert result.messages == {'speed': 201, 'load': 201, 'vibration': 40}
    assert result.predictions == 201 and sum(result.rejected.values()) == 0
    assert result.vibration_rate_source == 'from the bag'
    assert result.settings['vibration_sample_rate_hz'] == 10_000.0
    assert any("empty header.frame_id: taken as 'bearing'" in n for n in result.notices)
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert summary['notices'] == list(result.notices)
    text = (tmp_path / 'out' / 'summary.md').read_text()
    assert '## Warnings' in text and 'an empty frame_id taken as it' in text
    assert '10000 Hz (from the bag)' in text


def test_replay_with_a_static_load_and_no_load_topic(tmp_path, capsys):
    bag = _write_bag(tmp_path / 'noload', load_frame=None)
    code = replay_main(
        [str(bag), '--out', str(tmp_path / 'out'), '--static-load', '200,200,1000', '--no-report']
    )
    out = capsys.readouterr().out
    assert code == 0, out
    # Timer cycles at rate_hz (100 Hz) over the 2 s of speed messages.
    assert '0 rejected inputs, 0 failures' in out
    predictions = int(out.split(': ', 1)[1].split(' predictions')[0])
    assert 195 <= predictions <= 201  # 2 s at 100 Hz, give or take the edges
    settings = replay_settings(static_load='200,200,1000')
    assert settings['cycle_trigger'] == 'timer' and settings['static_load.force_z_n'] == 1000.0
    result = replay_bag(bag, tmp_path / 'again', settings)
    assert 'static (no load topic)' in (tmp_path / 'again' / 'summary.md').read_text()
    assert result.topics.keys() == {'speed', 'vibration'}
    # Without one, a bag without load is refused, naming what is missing.
    assert replay_main([str(bag), '--out', str(tmp_path / 'x'), '--no-report']) == 1


def test_sample_rate_measured_per_bag_and_a_wrong_given_rate_warned(tmp_path, capsys):
    slow = synthesize_rig_bag(
        tmp_path / 'slow', {'vibration_sample_rate_hz': 10_000.0}, duration_s=2.0
    )
    assert slow  # messages written
    synthesize_rig_bag(tmp_path / 'fast', {}, duration_s=2.0)  # 20 kHz
    settings = replay_settings()
    assert 'vibration_sample_rate_hz' not in settings  # not given: measured in each bag
    results = replay_many(
        [tmp_path / 'slow', tmp_path / 'fast'], tmp_path / 'out', settings, report=False
    )
    assert [r.settings['vibration_sample_rate_hz'] for r in results] == [10_000.0, 20_000.0]
    assert [r.vibration_rate_source for r in results] == ['from the bag'] * 2
    assert all(not r.notices for r in results)
    code = replay_main(
        [
            str(tmp_path / 'slow'),
            '--out',
            str(tmp_path / 'given'),
            '--no-report',
            '--vibration-rate',
            '10500',
        ]
    )
    err = capsys.readouterr().err
    assert code == 0
    # 5 % off: warned; 0.5 % would not be (the tolerance is 1 %).
    assert 'the given vibration sample rate 10500 Hz differs from the bag\'s 10000 Hz' in err
    assert '+5.0%' in err
    close = replay_bag(
        tmp_path / 'slow',
        tmp_path / 'close',
        replay_settings(vibration_rate=10_050.0),
        report=False,
    )
    assert close.notices == () and close.vibration_rate_source == 'given'


def test_replay_with_most_loads_rejected_fails_with_the_reason(tmp_path, capsys):
    synthesize_rig_bag(tmp_path / 'map', {'frame_id': 'map'}, duration_s=1.0)
    synthesize_rig_bag(tmp_path / 'good', {}, duration_s=1.0)
    result = replay_bag(tmp_path / 'map', tmp_path / 'one', replay_settings(), report=True)
    assert not result.ok and result.predictions == 0
    assert result.trouble == (
        f"most load messages rejected ({result.messages['load']}/{result.messages['load']}): "
        "frame_id 'map' is not 'bearing'"
    )
    assert '**FAILED: most load messages rejected' in (tmp_path / 'one' / 'summary.md').read_text()
    code = replay_main(
        [
            str(tmp_path / 'map'),
            str(tmp_path / 'good'),
            '--out',
            str(tmp_path / 'out'),
            '--no-report',
        ]
    )
    captured = capsys.readouterr()
    assert code == 1
    rows = {line.split()[0]: line for line in captured.out.splitlines() if line.strip()}
    assert rows['map'].rstrip().endswith('REJECTED: load')
    assert rows['good'].rstrip().endswith('ok')
    assert "ERROR: map: most load messages rejected" in captured.err


def test_replay_with_most_cycles_failed_fails_with_the_reason(tmp_path):
    # 2000 N m on 500 N of thrust: no equilibrium (the node test's impossible load).
    synthesize_rig_bag(
        tmp_path / 'moment',
        {'force_x': 0.0, 'force_y': 0.0, 'force_z': 500.0, 'moment_y': 2000.0},
        duration_s=0.5,
        vibration=False,
    )
    result = replay_bag(tmp_path / 'moment', tmp_path / 'out', replay_settings(), report=False)
    assert result.failures > 0 and not result.ok
    assert result.trouble.startswith(f'most cycles failed ({result.failures}/')
