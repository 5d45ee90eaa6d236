"""Load-trigger mode across a lasting clock step of the load stamps (NTP step, rig restart)."""

import pytest
from rosbags.highlevel import AnyReader

from acbb_ros.bag.writer import OFFLINE_CHUNK_SIZE, BagRecorder
from acbb_ros.monitor.core import MonitorCore
from acbb_ros.units import RPM

S = 1_000_000_000  # [ns]
PERIOD = S // 100  # loads at 100 Hz [ns]
WRENCH = ('bearing', (200.0, 200.0, 1000.0), (0.0, 0.0, 0.0))


def _loads(core, t0, count, step_ns=0, at=None):
    """Feed ``count`` loads at 100 Hz; stamps step by ``step_ns`` from load ``at`` on."""
    accepted = []
    for k in range(count):
        t = t0 + k * PERIOD
        core.on_speed(2000 * RPM, t)
        stamp = t + (step_ns if at is not None and k >= at else 0)
        accepted.append(core.on_load(*WRENCH, t, stamp_ns=stamp) is None)
    return accepted


@pytest.mark.parametrize('step_s', [10.0, -10.0])
def test_a_lasting_step_becomes_the_new_time_base(step_s):
    core = MonitorCore({'cycle_trigger': 'load', 'load_stamp_confirm': 10})
    accepted = _loads(core, 1000 * S, 200, step_ns=int(step_s * S), at=100)
    assert all(accepted[:100])
    # The first nine loads of the new base are rejected (counted), the tenth confirms it.
    assert accepted[100:109] == [False] * 9
    assert all(accepted[109:])
    assert core.counters.rejected['load'] == 9
    assert core.counters.time_base_changes == 1
    status = next(s for s in core.statuses(1000 * S + 200 * PERIOD) if s.suffix == 'inputs')
    assert status.values['time_base_changes'] == 1


def test_a_single_glitch_is_rejected_and_the_old_base_kept():
    core = MonitorCore({'cycle_trigger': 'load'})
    t0 = 1000 * S
    _loads(core, t0, 10)
    t = t0 + 10 * PERIOD
    assert core.on_load(*WRENCH, t, stamp_ns=t + 30 * S)  # one wild stamp: rejected
    assert core.on_load(*WRENCH, t + PERIOD, stamp_ns=t + PERIOD) is None  # old base goes on
    assert core.counters.time_base_changes == 0


def test_replay_spanning_a_clock_step_continues(tmp_path):
    """A bag whose load stamps step +10 s halfway: the replay goes on predicting after it."""
    from acbb_ros.replay.engine import replay_bag
    from acbb_ros.sim.sample_bags import synthesize_rig_bag

    synthesize_rig_bag(tmp_path / 'in', {'seed': 2}, duration_s=3.0)
    store_types = None
    with AnyReader([tmp_path / 'in']) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        start = reader.start_time
        rows = [(c.topic, t, raw) for c, t, raw in reader.messages()]
        store_types = reader.typestore
    with BagRecorder(
        tmp_path / 'stepped', topics, chunk_size=OFFLINE_CHUNK_SIZE, flush_interval_s=None
    ) as out:
        for topic, t, raw in rows:
            if topic.endswith('load') and t - start >= int(1.5 * S):
                msg = store_types.deserialize_cdr(raw, topics[topic])
                msg.header.stamp.sec += 10  # the rig's clock stepped 10 s ahead
                raw = store_types.serialize_cdr(msg, topics[topic])
            out.write(topic, raw, t)
    plain = replay_bag(tmp_path / 'in', tmp_path / 'out_plain')
    stepped = replay_bag(tmp_path / 'stepped', tmp_path / 'out_stepped')
    assert stepped.ok
    # Only the confirming loads (load_stamp_confirm - 1 = 9) are lost.
    assert plain.predictions - stepped.predictions == 9
    assert stepped.rejected.get('load', 0) == 9
