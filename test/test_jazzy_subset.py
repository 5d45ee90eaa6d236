"""The monitor's own message types without rosbags' whole Jazzy store (bag/jazzy_subset.py)."""

import runpy
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from acbb_ros.bag import jazzy_subset
from acbb_ros.bag.cdr import JazzyOnDemand, definition_store, message_store, typestore
from acbb_ros.bag.writer import message_definition
from acbb_ros.monitor.contract import INPUT_TYPES, RECORDED_TYPES
from acbb_ros.replay.engine import replay_bag
from acbb_ros.sim.sample_bags import synthesize_rig_bag

ROOT = Path(__file__).resolve().parents[1]


def _ball_states(bag, topic):
    """The positions of a JointState topic, read back with rosbags."""
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [
            np.asarray(reader.deserialize(raw, c.msgtype).position)
            for c, _, raw in reader.messages(connections=connections)
        ]


def test_the_file_is_what_the_installed_rosbags_defines():
    generator = runpy.run_path(str(ROOT / 'tools' / 'gen-jazzy-subset'))
    top, fielddefs = generator['expected']()
    assert jazzy_subset.TOP_LEVEL == top, 'stale: run tools/gen-jazzy-subset'
    assert jazzy_subset.FIELDDEFS == fielddefs, 'stale: run tools/gen-jazzy-subset'
    # Every type the node records or reads is in it.
    assert {*RECORDED_TYPES.values(), *(t for ts in INPUT_TYPES.values() for t in ts)} <= set(
        jazzy_subset.TOP_LEVEL
    )


@pytest.mark.parametrize('msgtype', sorted(jazzy_subset.FIELDDEFS))
def test_the_small_store_gives_the_whole_stores_definitions_and_digests(msgtype):
    small, whole = message_store(), typestore()
    assert small.generate_msgdef(msgtype, ros_version=2) == whole.generate_msgdef(
        msgtype, ros_version=2
    )
    assert small.hash_rihs01(msgtype) == whole.hash_rihs01(msgtype)
    # The definitions-only store (what a recorder opens with): the same texts and digests.
    bare = definition_store()
    assert bare.generate_msgdef(msgtype, ros_version=2) == whole.generate_msgdef(
        msgtype, ros_version=2
    )
    assert bare.hash_rihs01(msgtype) == whole.hash_rihs01(msgtype)
    assert message_definition(msgtype) == (
        whole.generate_msgdef(msgtype, ros_version=2)[0],
        whole.hash_rihs01(msgtype),
    )


def test_other_types_still_come_from_the_whole_store():
    # Not one of the monitor's: the writer falls back on rosbags' whole store.
    text, digest = message_definition('nav_msgs/msg/Odometry')
    assert (text, digest) == (
        typestore().generate_msgdef('nav_msgs/msg/Odometry', ros_version=2)[0],
        typestore().hash_rihs01('nav_msgs/msg/Odometry'),
    )
    assert 'nav_msgs/msg/Odometry' not in message_store().types


REPLAY_IN_A_FRESH_PROCESS = """
import sys
from acbb_ros.replay.engine import replay_bag
result = replay_bag(sys.argv[1], sys.argv[2], report=False)
assert result.ok and result.predictions > 0
print(sorted(m for m in sys.modules if m.startswith('rosbags.typesys.stores.')))
"""


def test_an_mcap_replay_does_not_load_the_whole_store(tmp_path):
    synthesize_rig_bag(tmp_path / 'in', {'seed': 3}, duration_s=1.5)
    done = subprocess.run(
        [
            sys.executable,
            '-c',
            REPLAY_IN_A_FRESH_PROCESS,
            str(tmp_path / 'in'),
            str(tmp_path / 'o'),
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,  # this tree's acbb_ros
    )
    # The EMPTY store only: ros2_jazzy imports every older distribution's store (~0.1 s).
    assert done.stdout.strip() == "['rosbags.typesys.stores.empty']", done.stdout


def test_a_bag_without_definitions_replays_with_the_whole_store(tmp_path):
    # A Humble-era bag: no message definitions in the file. The reader's default store
    # (loaded on demand) supplies them.
    for name in ('intact', 'bare'):
        synthesize_rig_bag(
            tmp_path / name, {'seed': 4}, duration_s=1.5, namespace='/db', storage='sqlite3'
        )
    (database,) = (tmp_path / 'bare').glob('*.db3')
    with sqlite3.connect(database) as connection:
        assert connection.execute('delete from message_definitions').rowcount == 3
    intact = replay_bag(tmp_path / 'intact', tmp_path / 'a', report=False)
    bare = replay_bag(tmp_path / 'bare', tmp_path / 'b', report=False)
    assert bare.ok and bare.predictions == intact.predictions == 150
    x, y = (_ball_states(r.output_bag, '/db/ball_states') for r in (intact, bare))
    assert len(x) == len(y) == 150 and all(np.array_equal(a, b) for a, b in zip(x, y, strict=True))
    assert bool(JazzyOnDemand()) and JazzyOnDemand().fielddefs is typestore().fielddefs
