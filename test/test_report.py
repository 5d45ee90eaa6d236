"""The replay report (acbb_ros/replay/report.py): what it leaves behind besides its files."""

import gc

import pytest

from acbb_ros.replay.engine import replay_bag
from acbb_ros.sim.sample_bags import synthesize_rig_bag


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """2 s of rig inputs: enough for a diagnosed window, so all three figures are drawn."""
    path = tmp_path_factory.mktemp('report') / 'rig'
    synthesize_rig_bag(path, {'seed': 4}, duration_s=2.0)
    return path


@pytest.mark.parametrize('collecting', [True, False], ids=['gc-on', 'gc-off'])
def test_report_puts_the_garbage_collector_back_as_it_was(bag, tmp_path, collecting):
    # The report pauses the cyclic collector while it draws; a caller that had it off
    # (or on) finds it so afterwards.
    was = gc.isenabled()
    try:
        if collecting:
            gc.enable()
        else:
            gc.disable()
        result = replay_bag(bag, tmp_path / 'out')
        assert gc.isenabled() is collecting
    finally:
        if was:
            gc.enable()
        else:
            gc.disable()
    names = {name.rsplit('/', 1)[-1] for name in result.files}
    assert {'inputs.png', 'sweep.png', 'envelope.png', 'summary.md'} <= names
