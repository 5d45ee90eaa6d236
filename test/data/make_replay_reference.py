"""Write ``replay_reference.npz``: the replay of the sample bags, for ``test_replay_speed``.

Run with the implementation whose outputs are the reference on ``sys.path``
(the one without the replay speed work: main at 06ce186):

    PYTHONPATH=<checkout> python test/data/make_replay_reference.py

For each bag of ``BAGS``: the values of every ``PREDICTION_STRIDE``-th prediction message and
of every signature and fault message of the output bag (topic, stamp, values), the diagnosis rows
and the verdict (as JSON text).
"""

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

BAGS = ('outer_defect_steady', 'healthy')
TOPICS = ('/ball_states', '/stiffness', '/displacement', '/signature', '/fault')
#: Every this many-th prediction message is kept (100 per second of bag: a fifth is plenty to
#: catch a change, and keeps the file at a few hundred kB).
PREDICTION_STRIDE = 5
PREDICTIONS = ('/ball_states', '/stiffness', '/displacement')


def outputs(bag):
    """{topic: (stamps (M,) [ns], values (M, K))} of the output bag."""
    found = {}
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic in TOPICS]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            found.setdefault(connection.topic, []).append((stamp, np.asarray(msg.position)))
    return {
        topic: (np.array([s for s, _ in rows]), np.array([v for _, v in rows]))
        for topic, rows in found.items()
    }


def main():
    from acbb_ros.replay.engine import replay_bag

    root = Path(__file__).resolve().parents[2]
    arrays = {}
    with tempfile.TemporaryDirectory() as work:
        for name in BAGS:
            result = replay_bag(root / 'bags' / name, Path(work) / name, report=False)
            for topic, (stamps, values) in outputs(result.output_bag).items():
                if topic in PREDICTIONS:
                    stamps, values = stamps[::PREDICTION_STRIDE], values[::PREDICTION_STRIDE]
                arrays[f'{name}{topic}/stamps'] = stamps
                arrays[f'{name}{topic}/values'] = values
            arrays[f'{name}/diagnoses'] = np.array(json.dumps(list(result.diagnoses)))
            arrays[f'{name}/verdict'] = np.array(json.dumps(result.verdict))
    target = Path(__file__).with_name('replay_reference.npz')
    np.savez_compressed(target, **arrays)
    print(f'wrote {target} ({target.stat().st_size / 1e3:.0f} kB)', file=sys.stderr)


if __name__ == '__main__':
    main()
