"""``acbb replay --scheduler``: bags as tasks on a real dask.distributed cluster (issue 11).

A scheduler and two workers are started as real processes (``dask
scheduler``, ``dask worker``) on loopback, on free ports, without dashboards,
and stopped by PID. The cluster's replay must give what the local replay
gives: the same summary table (but for the wall-time column), the same
summary.json (but for timings) and the same output messages.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip('distributed')

from rosbags.highlevel import AnyReader  # noqa: E402

from acbb_ros.cli.main import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BAGS = [ROOT / 'bags' / 'outer_defect_steady', ROOT / 'bags' / 'healthy']
DASK = Path(sys.executable).with_name('dask')
#: A worker connects and registers within a few seconds on this machine; a loaded CI machine
#: may take several times that.
START_TIMEOUT_S = 60.0
#: Summary values that depend on the run, not on the inputs: wall times.
RUN_DEPENDENT = {'elapsed_s', 'timing', 'speedup', 'files', 'out_dir', 'output_bag', 'bag'}


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _stop(process):
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture(scope='module')
def cluster(tmp_path_factory):
    """Address of a scheduler with two single-threaded workers, all on 127.0.0.1."""
    if not DASK.exists():
        pytest.skip(f'no {DASK}')
    work = tmp_path_factory.mktemp('cluster')
    address = f'tcp://127.0.0.1:{_free_port()}'
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON='False')
    processes = []
    logs = []
    try:
        log = open(work / 'scheduler.log', 'w')
        logs.append(log)
        processes.append(
            subprocess.Popen(
                [str(DASK), 'scheduler', '--host', '127.0.0.1', '--port', address.rsplit(':')[-1]]
                + ['--no-dashboard'],
                cwd=work,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        )
        for k in range(2):
            log = open(work / f'worker{k}.log', 'w')
            logs.append(log)
            processes.append(
                subprocess.Popen(
                    [str(DASK), 'worker', address, '--host', '127.0.0.1', '--nthreads', '1']
                    + ['--no-nanny', '--no-dashboard', '--local-directory', str(work / f'w{k}')],
                    cwd=work,
                    env=env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        deadline = time.monotonic() + START_TIMEOUT_S
        client = None
        while client is None:
            try:
                client = distributed.Client(address, timeout=5, set_as_default=False)
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        try:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        finally:
            client.close()
        yield address
    finally:
        for process in reversed(processes):
            _stop(process)
        for log in logs:
            log.close()


def _predictions(bag):
    out = {}
    with AnyReader([Path(bag)]) as reader:
        for connection, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.msgtype == 'sensor_msgs/msg/JointState':
                # Bytes, not floats: bit for bit, and a NaN equals itself.
                out[connection.topic, log_ns] = (tuple(msg.name), msg.position.tobytes())
    return out


def _summary(out_dir):
    data = json.loads((Path(out_dir) / 'summary.json').read_text())
    return {k: v for k, v in data.items() if k not in RUN_DEPENDENT}


def _table(text):
    """The summary table's rows without the 'x real time' column (wall time)."""
    lines = [line for line in text.splitlines() if line and not line.startswith('output:')]
    header = lines[0]
    start = header.index('x real time')
    end = header.index('status')
    return [line[:start] + line[end:] for line in lines]


def test_cluster_replay_equals_the_local_one(cluster, tmp_path, capsys):
    bags = [str(b) for b in BAGS]
    assert main(['replay', *bags, '--out', str(tmp_path / 'local'), '--no-progress']) == 0
    local = capsys.readouterr().out
    assert (
        main(
            ['replay', *bags, '--out', str(tmp_path / 'cluster'), '--no-progress']
            + ['--scheduler', cluster]
        )
        == 0
    )
    remote = capsys.readouterr().out
    assert _table(remote) == _table(local)
    for bag in BAGS:
        local_out, cluster_out = tmp_path / 'local' / bag.name, tmp_path / 'cluster' / bag.name
        assert _summary(cluster_out) == _summary(local_out)
        assert sorted(p.name for p in cluster_out.iterdir()) == sorted(
            p.name for p in local_out.iterdir()
        )
        # The same inputs through the same code: the same values, bit for bit.
        assert _predictions(cluster_out / 'bag') == _predictions(local_out / 'bag')


def test_a_bad_bag_is_an_error_row_not_a_lost_fleet(cluster, tmp_path, capsys):
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(b'not an mcap file')
    argv = ['replay', str(BAGS[1]), str(broken), '--out', str(tmp_path / 'out')]
    assert main([*argv, '--no-progress', '--scheduler', cluster]) == 1
    captured = capsys.readouterr()
    assert 'ERROR' in captured.out and 'broken' in captured.out
    assert (tmp_path / 'out' / 'healthy' / 'summary.json').exists()


def test_no_scheduler_at_the_address(tmp_path, capsys):
    address = f'tcp://127.0.0.1:{_free_port()}'
    argv = ['replay', str(BAGS[1]), '--out', str(tmp_path / 'out'), '--no-progress']
    assert main([*argv, '--scheduler', address]) == 1
    err = capsys.readouterr().err
    assert '--scheduler' in err and address in err
    assert not (tmp_path / 'out').exists()


def test_scheduler_and_jobs_exclude_each_other(tmp_path, capsys):
    argv = ['replay', str(BAGS[1]), '--out', str(tmp_path / 'out'), '--jobs', '2']
    assert main([*argv, '--scheduler', 'tcp://127.0.0.1:1']) == 1
    assert '--scheduler' in capsys.readouterr().err
    shutil.rmtree(tmp_path / 'out', ignore_errors=True)
