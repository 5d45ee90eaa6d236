"""
Tests of acbb_ros.ros.topic_tools: the pure formatter and statistics, then the
commands against a real publisher in a subprocess.
"""

import io
import math
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

import acbb_ros
from acbb_ros.ros.topic_tools import (
    TopicToolError,
    format_message,
    rate_statistics,
    select_field,
    topic_main,
)

# Needs a ROS installation to import at all (rclpy, message packages).
pytestmark = pytest.mark.ros

REPO_ROOT = Path(acbb_ros.__file__).resolve().parent.parent
TOPIC = '/acbb_test/x'
RATE_HZ = 50.0
#: Generous discovery wait for the commands that poll for one topic (they
#: return as soon as it shows up): discovery takes up to ~3 s here, more
#: under load.
DISCOVERY = '15'


def wrench_message():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Vector3, Wrench, WrenchStamped
    from std_msgs.msg import Header

    return WrenchStamped(
        header=Header(stamp=Time(sec=3, nanosec=250), frame_id=''),
        wrench=Wrench(force=Vector3(x=1.5, y=-2.0, z=0.0), torque=Vector3(x=0.0, y=0.0, z=1e-3)),
    )


def test_format_nested_message():
    text = format_message(wrench_message())
    assert text.splitlines()[:5] == [
        'header:',
        '  stamp:',
        '    sec: 3',
        '    nanosec: 250',
        "  frame_id: ''",
    ]
    # The output is YAML and round-trips to the field values.
    loaded = yaml.safe_load(text)
    assert loaded['wrench']['force'] == {'x': 1.5, 'y': -2.0, 'z': 0.0}
    assert loaded['wrench']['torque']['z'] == 1e-3


def test_format_sequences():
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

    msg = Float64MultiArray(
        layout=MultiArrayLayout(dim=[MultiArrayDimension(label='ball', size=2, stride=2)]),
        data=[0.5, -1.25],
    )
    loaded = yaml.safe_load(format_message(msg))
    assert loaded == {
        'layout': {'dim': [{'label': 'ball', 'size': 2, 'stride': 2}], 'data_offset': 0},
        'data': [0.5, -1.25],
    }
    assert format_message(Float64MultiArray()).splitlines()[-1] == 'data: []'


def test_format_scalars():
    assert format_message(2.5) == '2.5'
    assert format_message('') == "''"
    assert format_message(7) == '7'
    assert format_message(True) == 'true'


def test_select_field():
    msg = wrench_message()
    assert select_field(msg, 'header.stamp.sec') == 3
    assert select_field(msg, 'wrench.force.x') == 1.5
    assert select_field(msg, None) is msg
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

    arr = Float64MultiArray(
        layout=MultiArrayLayout(dim=[MultiArrayDimension(label='ball')]), data=[4.0, 5.0]
    )
    assert select_field(arr, 'layout.dim.0.label') == 'ball'
    assert select_field(arr, 'data.1') == 5.0
    with pytest.raises(TopicToolError, match='force'):
        select_field(msg, 'wrench.forse')
    with pytest.raises(TopicToolError):
        select_field(arr, 'data.9')


def test_rate_statistics():
    # Exactly 50 Hz: 10 intervals of 20 ms.
    stats = rate_statistics([k * 20_000_000 for k in range(11)])
    assert stats.window == 10
    assert stats.rate_hz == pytest.approx(50.0)
    assert stats.min_period_s == pytest.approx(0.02) == stats.max_period_s
    assert stats.std_dev_s == pytest.approx(0.0, abs=1e-12)
    # Alternating 10 ms / 30 ms: mean 20 ms, population std dev 10 ms.
    stamps, t = [0], 0
    for k in range(20):
        t += 10_000_000 if k % 2 == 0 else 30_000_000
        stamps.append(t)
    stats = rate_statistics(stamps)
    assert stats.rate_hz == pytest.approx(50.0)
    assert stats.std_dev_s == pytest.approx(0.01)
    assert (stats.min_period_s, stats.max_period_s) == pytest.approx((0.01, 0.03))
    assert rate_statistics([5]) is None
    assert rate_statistics([5, 5]) is None
    assert 'average rate: 50.000' in stats.format()


PUBLISHER = textwrap.dedent('''
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import Float64

    rclpy.init()
    node = rclpy.create_node('acbb_test_publisher')
    pub = node.create_publisher(Float64, '/acbb_test/x', 10)
    count = [0]

    def tick():
        pub.publish(Float64(data=0.5 * count[0]))
        count[0] += 1

    node.create_timer(0.02, tick)   # 50 Hz
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


@pytest.fixture(scope='module')
def publisher(tmp_path_factory):
    script = tmp_path_factory.mktemp('pub') / 'pub.py'
    script.write_text(PUBLISHER)
    proc = subprocess.Popen([sys.executable, str(script)])
    time.sleep(0.5)
    assert proc.poll() is None, 'publisher died'
    yield proc
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def run(argv):
    out = io.StringIO()
    code = topic_main(argv, out=out)
    return code, out.getvalue()


def test_list(publisher):
    # list cannot poll for one topic: it collects for the discovery period.
    # Discovery now and then takes longer than that, so try a few times.
    for _attempt in range(4):
        code, text = run(['list', '-t', '--discovery-timeout', '3'])
        assert code == 0
        if TOPIC in text:
            break
    assert f'{TOPIC} [std_msgs/msg/Float64]' in text.splitlines()
    code, text = run(['list', '--discovery-timeout', '3'])
    assert code == 0 and '[' not in text


def test_info(publisher):
    code, text = run(['info', TOPIC, '--discovery-timeout', DISCOVERY])
    assert code == 0
    lines = text.splitlines()
    assert lines[0] == 'Type: std_msgs/msg/Float64'
    assert 'Publisher count: 1' in lines
    assert 'Subscription count: 0' in lines
    code, text = run(['info', TOPIC, '-v', '--discovery-timeout', DISCOVERY])
    assert code == 0
    assert 'Node name: acbb_test_publisher' in text
    assert 'Endpoint type: PUBLISHER' in text
    assert '  Reliability: RELIABLE' in text


def test_echo_once(publisher):
    code, text = run(
        ['echo', TOPIC, '--once', '--timeout', '30', '--discovery-timeout', DISCOVERY]
    )
    assert code == 0
    body, end = text.rsplit('---', 1)
    assert end.strip() == '' and text.count('---') == 1
    value = yaml.safe_load(body)['data']
    assert value >= 0.0 and (2 * value).is_integer()


def test_echo_count_and_field(publisher):
    code, text = run(
        [
            'echo',
            TOPIC,
            '--count',
            '3',
            '--field',
            'data',
            '--timeout',
            '30',
            '--discovery-timeout',
            DISCOVERY,
        ]
    )
    assert code == 0
    values = [float(chunk) for chunk in text.split('---') if chunk.strip()]
    assert len(values) == 3
    # Consecutive messages of the publisher's counter (step 0.5).
    assert all(b - a == pytest.approx(0.5) for a, b in zip(values, values[1:], strict=False))


def test_echo_bad_field(publisher, capsys):
    code, _ = run(
        [
            'echo',
            TOPIC,
            '--once',
            '--field',
            'nope',
            '--timeout',
            '30',
            '--discovery-timeout',
            DISCOVERY,
        ]
    )
    assert code == 1
    assert 'ERROR:' in capsys.readouterr().err


def test_hz(publisher):
    code, text = run(['hz', TOPIC, '--duration', '3', '--discovery-timeout', DISCOVERY])
    assert code == 0
    rates = [
        float(line.split(':')[1]) for line in text.splitlines() if line.startswith('average rate:')
    ]
    assert rates
    # A loose band: the 2 shared cores can delay timer callbacks, so only
    # check the order of magnitude of the 50 Hz publisher.
    assert 0.5 * RATE_HZ < rates[-1] < 1.5 * RATE_HZ
    assert not math.isnan(rates[-1])


def test_absent_topic(capsys):
    code, _ = run(['info', '/acbb_test/absent', '--discovery-timeout', '0.5'])
    assert code == 1
    assert 'ERROR: topic /acbb_test/absent not found' in capsys.readouterr().err
    code, _ = run(['echo', '/acbb_test/absent', '--once', '--discovery-timeout', '0.3'])
    assert code == 1


def test_usage_errors(capsys):
    assert topic_main([]) == 1
    assert topic_main(['hz', TOPIC, '--window', '0']) == 1
    assert topic_main(['echo', TOPIC, '--timeout', '-1']) == 1
    capsys.readouterr()
