"""The MFPT validation pipeline on generated records: .mat files, bags, extraction, tables.

The real records are CC BY-NC-SA 4.0 and never part of the repository, so
these tests write small ``.mat`` files of the same layout (a struct
``bearing`` with ``gs``, ``sr``, ``rate``, ``load``, and the published
frequencies beside it) with scipy and check every step on them; bags are read
back with rosbags' ``AnyReader``.
"""

import io
import json
import math
import tarfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from rosbags.highlevel import AnyReader

from acbb_ros.cli.main import main
from acbb_ros.errors import ConfigError, ReplayError
from acbb_ros.model.bearing import load_bearing
from acbb_ros.replay import mfpt
from acbb_ros.units import LBF, STANDARD_GRAVITY

SHAFT_HZ = 25.0
#: Sample rate of the generated records [Hz]: low enough to keep the tests
#: fast, high enough for a 3 kHz resonance (the envelope band) below Nyquist.
TEST_RATE = 12_000.0


def _write_mat(path, gs, *, sr=TEST_RATE, rate=SHAFT_HZ, load=270.0, bpfo=81.125):
    path.parent.mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(
        str(path),
        {
            'bearing': {'gs': np.asarray(gs)[:, None], 'sr': sr, 'rate': rate, 'load': load},
            'BPFO': bpfo,
            'BPFI': 118.875,
            'BSF': 63.91,
            'FTF': 14.8375,
        },
    )
    return path


def _outer_race_gs(duration_s, rate=TEST_RATE, seed=3):
    """Impacts at the published BPFO ringing a 3 kHz resonance, with noise [g]."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * rate)) / rate
    out = 0.05 * rng.standard_normal(t.size)
    bpfo = mfpt.PUBLISHED_ORDERS['outer_race'] * SHAFT_HZ
    ring = np.exp(-2 * math.pi * 3000.0 * 0.05 * t[:200]) * np.sin(2 * math.pi * 3000.0 * t[:200])
    for k in range(int(duration_s * bpfo)):
        start = int(round(k / bpfo * rate))
        end = min(start + ring.size, t.size)
        out[start:end] += 1.0 * ring[: end - start]
    return out


def _read_bag(path):
    out = {}
    with AnyReader([Path(path)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((log_ns, msg))
    return types, out


def test_read_record_converts_g_and_lbf_to_si(tmp_path):
    gs = np.linspace(-1.0, 1.0, int(TEST_RATE * 1.5))
    path = _write_mat(tmp_path / 'train' / 'InnerRaceFault_vload_3.mat', gs, load=100.0)
    record = mfpt.read_record(path)
    assert record.name == 'InnerRaceFault_vload_3'
    assert record.split == 'train'
    assert record.true_type == 'inner_race'
    assert record.sample_rate == TEST_RATE and record.shaft_hz == SHAFT_HZ
    assert record.load_lbf == 100.0
    # Exact: one multiplication each way (savemat stores doubles).
    assert record.load_n == 100.0 * LBF
    np.testing.assert_array_equal(record.acceleration, gs * STANDARD_GRAVITY)
    assert record.duration_s == pytest.approx(1.5)


def test_read_record_refuses_other_published_frequencies(tmp_path):
    path = _write_mat(tmp_path / 'test' / 'baseline_3.mat', np.zeros(20_000), bpfo=90.0)
    with pytest.raises(ReplayError, match='BPFO'):
        mfpt.read_record(path)


@pytest.mark.parametrize(
    ('name', 'kind'),
    [
        ('baseline_1', 'none'),
        ('OuterRaceFault_3', 'outer_race'),
        ('OuterRaceFault_vload_7', 'outer_race'),
        ('InnerRaceFault_vload_1', 'inner_race'),
    ],
)
def test_true_type_from_the_record_name(name, kind):
    assert mfpt.true_type_of(name) == kind


def test_true_type_refuses_an_unknown_name():
    with pytest.raises(ReplayError, match='not an MFPT record'):
        mfpt.true_type_of('BallFault_1')


def test_bag_holds_the_record_as_the_monitor_inputs(tmp_path):
    gs = np.random.default_rng(1).standard_normal(int(TEST_RATE * 1.05) + 17)
    record = mfpt.read_record(_write_mat(tmp_path / 'train' / 'OuterRaceFault_1.mat', gs))
    counts = mfpt.write_record_bag(record, tmp_path / 'bag', block_samples=1000)
    types, messages = _read_bag(tmp_path / 'bag')
    assert types == {
        '/speed': 'std_msgs/msg/Float64',
        '/load': 'geometry_msgs/msg/WrenchStamped',
        '/vibration': 'std_msgs/msg/Float64MultiArray',
    }
    assert counts == {topic: len(messages[topic]) for topic in types}
    # States from the first instant to the end, at STATE_RATE_HZ: 0, 10 ms, ..., 1.05 s.
    ticks = int(math.floor(record.duration_s * mfpt.STATE_RATE_HZ + 1e-9)) + 1
    assert len(messages['/speed']) == len(messages['/load']) == ticks
    start = mfpt.RECORD_EPOCH_NS
    assert [t for t, _ in messages['/speed']][:2] == [start, start + 10_000_000]
    for _, msg in messages['/speed']:
        assert msg.data == 2 * math.pi * SHAFT_HZ
    for t, msg in messages['/load']:
        f, m = msg.wrench.force, msg.wrench.torque
        assert (f.x, f.y, f.z) == (0.0, -270.0 * LBF, 0.0)  # radial only: no thrust
        assert (m.x, m.y, m.z) == (0.0, 0.0, 0.0)
        assert msg.header.frame_id == 'bearing'
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == t
    # Every sample, in order, in m/s^2; block i logged when its last sample is due.
    blocks = messages['/vibration']
    data = np.concatenate([np.asarray(msg.data) for _, msg in blocks])
    np.testing.assert_array_equal(data, gs * STANDARD_GRAVITY)
    ends = np.cumsum([len(msg.data) for _, msg in blocks])
    expected = [start + int(round(end * 1e9 / TEST_RATE)) for end in ends]
    assert [t for t, _ in blocks] == expected
    assert [msg.layout.dim[0].size for _, msg in blocks] == [len(msg.data) for _, msg in blocks]
    assert len(blocks[-1][1].data) == gs.size % 1000  # the short last block is kept
    # The experiment's thrust goes into Fz, nothing else changes.
    mfpt.write_record_bag(record, tmp_path / 'thrust', block_samples=1000, thrust_n=300.0)
    _, thrusted = _read_bag(tmp_path / 'thrust')
    assert {(m.wrench.force.y, m.wrench.force.z) for _, m in thrusted['/load']} == {
        (-270.0 * LBF, 300.0)
    }


def _tar(path, members):
    with tarfile.open(path, 'w:gz') as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


def test_extract_takes_only_the_records(tmp_path):
    archive = _tar(
        tmp_path / 'a.tar.gz',
        {
            'pkg-1/data/real_bearings/train/baseline_1.mat': b'one',
            'pkg-1/data/real_bearings/test/OuterRaceFault_3.mat': b'two',
            'pkg-1/data/signals/real_train/baseline_1.csv': b'not a record',
            'pkg-1/data/real_bearings/train/../../../../evil.mat': b'outside',
            'pkg-1/data/real_bearings/other/x.mat': b'another folder',
            'pkg-1/src/module.py': b'code',
        },
    )
    records = tmp_path / 'records'
    assert mfpt.extract_records(archive, records) == 2
    found = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob('*') if p.is_file())
    assert found == [
        'a.tar.gz',
        'records/test/OuterRaceFault_3.mat',
        'records/train/baseline_1.mat',
    ]
    assert (records / 'train' / 'baseline_1.mat').read_bytes() == b'one'


def test_fetch_refuses_a_cache_inside_the_repository():
    repo = Path(mfpt.__file__).resolve().parents[2]
    with pytest.raises(ConfigError, match='CC BY-NC-SA'):
        mfpt.fetch(repo / 'out' / 'mfpt-cache')


def test_fetch_refuses_an_archive_with_another_checksum(tmp_path):
    (tmp_path / mfpt.SDIST_FILE).write_bytes(b'not the archive')
    with pytest.raises(ReplayError, match='sha256'):
        mfpt.fetch(tmp_path)
    assert not (tmp_path / 'records').exists()


def test_default_cache_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert mfpt.default_cache_dir() == tmp_path / 'acbb_ros' / 'mfpt'


def test_bundled_bearing_gives_the_published_fault_orders():
    """The published factors and the bundled geometry agree at the free contact angle (0 deg)."""
    from acbb_ros.model.kinematics import defect_frequencies

    bearing = load_bearing(mfpt.BEARING)
    f = defect_frequencies(bearing, 2 * math.pi * SHAFT_HZ, bearing.free_contact_angle)
    # The published factors have 4 significant digits: agreement to 0.05 %.
    assert f.bpfo / SHAFT_HZ == pytest.approx(mfpt.PUBLISHED_ORDERS['outer_race'], rel=5e-4)
    assert f.bpfi / SHAFT_HZ == pytest.approx(mfpt.PUBLISHED_ORDERS['inner_race'], rel=5e-4)
    # BSF: the published 63.91 Hz is 0.1 % above the relation's 63.86 Hz.
    assert f.bsf / SHAFT_HZ == pytest.approx(mfpt.PUBLISHED_ORDERS['rolling_element'], rel=2e-3)


def _row(name, true, reported, level, matched=math.nan, windows=3, alarms=0):
    order = mfpt.PUBLISHED_ORDERS.get(reported, mfpt.PUBLISHED_ORDERS.get(true, math.nan))
    return mfpt.Row(
        name=name,
        true_type=true,
        load_lbf=270.0,
        sample_rate=97656.0,
        shaft_hz=25.0,
        duration_s=6.0,
        status='ok',
        level=level,
        reported=reported,
        windows=windows,
        alarm_windows=alarms,
        alarms=('warn outer_race',) * alarms,
        predicted_hz=math.nan,
        matched_hz=matched,
        published_hz=order * 25.0,
        predictions=600,
        rejected=0,
        failures=0,
        top_reason='',
    )


def test_reported_type_with_and_without_a_named_type():
    assert mfpt.reported_type(None) == 'not assessed'
    assert mfpt.reported_type({'level': 'ok'}) == 'none'
    assert mfpt.reported_type({'level': 'warn'}) == 'outer_race'  # BPFO-only diagnosis
    assert mfpt.reported_type({'level': 'fault', 'fault_type': 'inner_race'}) == 'inner_race'
    assert mfpt.reported_type({'level': 'ok', 'fault_type': 'inner_race'}) == 'none'


def test_confusion_and_targets():
    bpfo = 3.245 * 25.0
    rows = [
        _row('baseline_1', 'none', 'none', 'ok'),
        _row('baseline_2', 'none', 'outer_race', 'warn', matched=bpfo, alarms=1),
        _row('OuterRaceFault_1', 'outer_race', 'outer_race', 'fault', matched=bpfo * 1.01),
        _row('OuterRaceFault_2', 'outer_race', 'outer_race', 'fault', matched=bpfo * 1.03),
        _row('InnerRaceFault_vload_1', 'inner_race', 'inner_race', 'fault', matched=118.9),
        _row('InnerRaceFault_vload_2', 'inner_race', 'not assessed', '-', windows=0),
    ]
    table = mfpt.confusion(rows)
    assert table['none'] == {
        'none': 1,
        'outer_race': 1,
        'inner_race': 0,
        'rolling_element': 0,
        'not assessed': 0,
    }
    assert table['outer_race']['outer_race'] == 2
    assert table['inner_race']['inner_race'] == table['inner_race']['not assessed'] == 1
    assert rows[2].matched_error == pytest.approx(0.01)
    results = {text.split(' ')[0]: (met, detail) for text, met, detail in mfpt.targets(rows)}
    # OuterRaceFault_2 is 3 % off: outside the 2 % target.
    assert results['outer-race'] == (False, '1/2 (missed: OuterRaceFault_2)')
    assert results['no'][0] is False and 'baseline_2' in results['no'][1]
    assert results['baselines'][0] is False
    assert results['baselines'][1].endswith(
        'false alarms: 1/6 diagnosed healthy windows (1 warn outer_race)'
    )
    assert results['inner-race'] == (False, '1/2')
    text = mfpt.confusion_table(rows)
    assert text.splitlines()[0].startswith('| true \\ reported | none | outer_race |')
    assert '| outer_race      | 0    | 2' in text


def test_validate_command_end_to_end(tmp_path, capsys):
    cache = tmp_path / 'cache'
    records = cache / 'records'
    _write_mat(records / 'train' / 'OuterRaceFault_1.mat', _outer_race_gs(3.0))
    noise = 0.05 * np.random.default_rng(5).standard_normal(int(3.0 * TEST_RATE))
    _write_mat(records / 'train' / 'baseline_1.mat', noise)
    # As after a completed download (fetch checks this marker, nothing is downloaded).
    (records / '.complete').write_text(mfpt.SDIST_SHA256 + '\n')
    code = main(
        [
            'validate',
            'mfpt',
            '--cache',
            str(cache),
            '--out',
            str(tmp_path / 'out'),
            '--json',
            str(tmp_path / 'rows.json'),
        ]
    )
    out = capsys.readouterr().out
    data = json.loads((tmp_path / 'rows.json').read_text())
    rows = {r['name']: r for r in data['rows']}
    assert list(rows) == ['baseline_1', 'OuterRaceFault_1']  # baselines first
    assert '| OuterRaceFault_1 | outer_race | 270' in out
    assert sum(sum(v.values()) for v in data['confusion'].values()) == 2
    for name in rows:
        assert (cache / 'bags' / f'{name}_b{mfpt.BLOCK_SAMPLES}' / 'metadata.yaml').is_file()
        assert (tmp_path / 'out' / name / 'bag' / 'metadata.yaml').is_file()
    loads = int(3.0 * mfpt.STATE_RATE_HZ) + 1
    # The bundled deep-groove MFPT bearing takes the radial loads without thrust: every one is
    # solved, and the generated outer-race record is found at the published BPFO.
    out_row = rows['OuterRaceFault_1']
    assert out_row['predictions'] == loads and out_row['rejected'] == 0
    assert out_row['status'] == 'ok' and out_row['reported'] == 'outer_race'
    # 2 %: the target for the MFPT records.
    assert abs(out_row['matched_error']) <= mfpt.FREQUENCY_TARGET
    assert rows['baseline_1']['reported'] == 'none'
    assert rows['baseline_1']['alarms'] == []
    targets = {t['target'].split(' ')[0]: t['met'] for t in data['targets']}
    # No inner-race record here: that target cannot be met, so the exit code says a miss.
    assert targets == {'outer-race': True, 'no': True, 'baselines': True, 'inner-race': False}
    assert code == 2


def test_validate_rejects_an_unknown_record(tmp_path, capsys):
    records = tmp_path / 'records'
    _write_mat(records / 'train' / 'baseline_1.mat', np.zeros(int(TEST_RATE)))
    (records / '.complete').write_text(mfpt.SDIST_SHA256 + '\n')
    code = main(['validate', 'mfpt', '--cache', str(tmp_path), '--records', 'baseline_9'])
    assert code == 1
    assert "--records: no record 'baseline_9'" in capsys.readouterr().err


def test_validate_rejects_an_unknown_option(tmp_path, capsys):
    code = main(['validate', 'mfpt', '--cache', str(tmp_path), '--option', 'diagnosis.windw_s=2'])
    assert code == 1
    err = capsys.readouterr().err
    assert "unknown setting 'diagnosis.windw_s'" in err and 'diagnosis.window_s' in err
