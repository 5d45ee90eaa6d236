"""
Tests of acbb_ros.ros.rig_node: the simulated rig, as a pure schema and as a real process.

The pure parts (parameter schema and validator, speed and load profiles, the
ball-pass order tracker) are tested in-process. The node is started as a real
subprocess (``python -m acbb_ros.ros.rig_node`` of the same acbb_ros this test
imports) in a namespace of its own and observed from this process through an
rclpy Context of its own (``ros_context``), as the bearing monitor would see
it: message values and types, the graph, block sizes and rates, the envelope
of the vibration it streams, the ramp, run-time parameter changes, stopping
by SIGINT/SIGTERM/``duration_s`` and refusing impossible parameters.

Discovery between processes takes up to ~2.5 s here and the first messages
can be lost, so every wait polls with a deadline of ``DEADLINE_S`` and no test
relies on the first message.
"""

import dataclasses
import importlib.metadata
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import signal as dsp

import acbb_ros
from acbb_ros.model.bearing import load_bearing, read_yaml
from acbb_ros.errors import ConfigError
from acbb_ros.model.kinematics import defect_frequencies
from acbb_ros.paths import config_dir
from acbb_ros.sim.rig import (
    bpfo_order,
    LoadProfile,
    OrderTracker,
    PARAMETERS,
    rig_settings_from_mapping,
    SpeedProfile,
)
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import RPM

DEADLINE_S = 20.0
#: A stopped rig must be gone within this [s]; it normally takes < 0.5 s.
STOP_S = 10.0
PACKAGE_ROOT = str(Path(acbb_ros.__file__).resolve().parent.parent)


# --- pure: schema, validator, profiles, order ------------------------------------------------
def test_bundled_rig_yaml_lists_every_parameter_at_its_default():
    document = read_yaml(config_dir() / 'rig.yaml')
    values = document['bearing_rig']['ros__parameters']
    assert set(values) == set(PARAMETERS.names)
    assert values == {spec.name: spec.default for spec in PARAMETERS}
    for name, value in values.items():  # types too: a YAML 50 is not 50.0
        assert type(value) is type(PARAMETERS[name].default), name
    settings = rig_settings_from_mapping(values)
    assert settings.speed.at(0.0) == pytest.approx(2000 * RPM)
    assert settings.load.nominal == Load(200.0, 200.0, 1000.0, 0.0, 0.0)


@pytest.mark.ros
@pytest.mark.parametrize(
    'name, value',
    [
        ('rate_hz', 0.0),
        ('rate_hz', 100),
        ('vibration_block_size', 0),
        ('vibration_block_size', 10.0),
        ('speed_profile', 'zigzag'),
        ('speed_rpm', 1e9),
        ('speed_rpm', float('nan')),
        ('ramp_duration_s', 0.0),
        ('load_variation', 1.5),
        ('load_variation_period_s', 0.0),
        ('damping_ratio', 0.0),
        ('slip_jitter', 0.3),
        ('noise_rms', -1.0),
        ('seed', -1),
        ('defect_enabled', 'yes'),
        ('frame_id', ''),
        ('bearing', 3),
        ('speed_rmp', 1.0),
    ],
)
def test_validator_rejects_impossible_values_naming_the_parameter(name, value):
    with pytest.raises(ConfigError) as error:
        rig_settings_from_mapping({name: value})
    assert error.value.key == name and name in str(error.value)


def test_resonance_above_nyquist_is_rejected():
    with pytest.raises(ConfigError, match='resonance_hz'):
        rig_settings_from_mapping({'vibration_sample_rate_hz': 5000.0, 'resonance_hz': 4000.0})


def test_speed_profiles():
    steady = SpeedProfile('steady', 10.0, 0.0, 0.0, 1.0)
    assert steady.at(123.0) == 10.0
    ramp = SpeedProfile('ramp', 0.0, 50.0, 250.0, 4.0)
    np.testing.assert_allclose(
        ramp.at([-1.0, 0.0, 1.0, 4.0, 100.0]), [50.0, 50.0, 100.0, 250.0, 250.0]
    )


def test_load_profile_scales_the_whole_load():
    profile = LoadProfile(Load(200.0, 200.0, 1000.0, 1.0, -2.0), 0.05, 10.0)
    assert profile.at(0.0) == Load(200.0, 200.0, 1000.0, 1.0, -2.0)
    quarter = profile.at(2.5)  # sin = 1
    assert quarter.fz == pytest.approx(1050.0) and quarter.fx == pytest.approx(210.0)
    assert quarter.my == pytest.approx(-2.1)


def test_order_tracker_solves_only_beyond_the_tolerance():
    bearing = load_bearing('b218')
    tracker = OrderTracker(bearing)
    load = Load(200.0, 200.0, 1000.0)
    order, converged = tracker.update(2000 * RPM, load)
    assert converged and tracker.solves == 1
    # The order is the solver's BPFO over the shaft frequency.
    solution = BearingModel(bearing).solve(load, 2000 * RPM)
    assert order == pytest.approx(solution.frequencies.bpfo / (2000 / 60), rel=1e-9)
    # Within 1 %: no solve; beyond: a solve (speed, then force).
    assert tracker.update(2010 * RPM, Load(201.0, 201.0, 1004.0)) == (order, None)
    assert tracker.update(2050 * RPM, load)[1] is True
    assert tracker.update(2050 * RPM, Load(200.0, 200.0, 1030.0))[1] is True
    assert tracker.solves == 3


def test_order_tracker_keeps_the_last_order_when_the_model_fails():
    tracker = OrderTracker(load_bearing('b218'))
    # Before any solve: the order at the free contact angle (40 deg).
    assert tracker.order == pytest.approx(bpfo_order(tracker.bearing, math.radians(40.0)))
    good, _ = tracker.update(2000 * RPM, Load(200.0, 200.0, 1000.0))
    real_solve = tracker._model.solve

    def failing_solve(*args, **kwargs):
        # A real solution, reported as not converged (what the solver does
        # when Newton fails: it reports, it does not raise).
        return dataclasses.replace(
            real_solve(*args, **kwargs), converged=False, loaded_contact_angle=0.0
        )

    tracker._model.solve = failing_solve
    order, converged = tracker.update(3000 * RPM, Load(200.0, 200.0, 1000.0))
    assert converged is False and order == good and tracker.failures == 1


def test_console_script_is_declared():
    (entry,) = importlib.metadata.entry_points(group='console_scripts', name='bearing_rig')
    # Through acbb_ros.cli.nodes, which runs acbb_ros.ros.rig_node:main (or, without ROS,
    # says to install the [ros] extra).
    assert entry.value == 'acbb_ros.cli.nodes:bearing_rig'


# --- the process ---------------------------------------------------------------------------
class Rig:
    """A ``bearing_rig`` subprocess; stderr goes to a temporary file (no pipe to fill)."""

    def __init__(self, namespace, *parameters, extra_args=()):
        self.namespace = namespace
        self._stderr = tempfile.TemporaryFile(mode='w+')
        env = dict(os.environ)  # keeps LD_LIBRARY_PATH and the ROS_* of conftest
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [PACKAGE_ROOT, env.get('PYTHONPATH')]))
        command = [
            sys.executable,
            '-m',
            'acbb_ros.ros.rig_node',
            '--ros-args',
            '-r',
            f'__ns:={namespace}',
            *extra_args,
        ]
        for parameter in parameters:
            command += ['-p', parameter]
        self.process = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=self._stderr, env=env
        )

    def topic(self, name):
        return f'{self.namespace}/{name}'

    def wait(self, timeout):
        """Exit code, or None if still running after ``timeout`` [s]."""
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, signum=signal.SIGINT):
        """Send ``signum``; return (exit code or None, seconds until exit)."""
        start = time.monotonic()
        if self.process.poll() is None:
            self.process.send_signal(signum)
        code = self.wait(STOP_S)
        return code, time.monotonic() - start

    @property
    def stderr(self):
        self._stderr.seek(0)
        return self._stderr.read()

    def close(self):
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            if self.wait(STOP_S) is None:
                # Only if SIGINT did not work: SIGKILL leaves Fast DDS files in
                # /dev/shm, but a hung test must not leave a process behind.
                self.process.kill()
                self.process.wait()
        self._stderr.close()


@pytest.fixture
def start_rig():
    rigs = []

    def start(*parameters, namespace=None, extra_args=()):
        namespace = namespace or f'/test_rig_{os.getpid()}_{len(rigs)}'
        rig = Rig(namespace, *parameters, extra_args=extra_args)
        rigs.append(rig)
        return rig

    yield start
    for rig in rigs:
        rig.close()


class Listener:
    """A node in the test's own context that records what the rig publishes."""

    def __init__(self, context, rig):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float64, Float64MultiArray
        import rclpy

        self.node = rclpy.create_node(f'rig_listener_{os.getpid()}', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.speed, self.load, self.vibration = [], [], []
        for name, kind, store in (
            ('speed', Float64, self.speed),
            ('load', WrenchStamped, self.load),
            ('vibration', Float64MultiArray, self.vibration),
        ):
            self.node.create_subscription(
                kind,
                rig.topic(name),
                lambda message, store=store: store.append((time.monotonic(), message)),
                100,
            )

    def spin_until(self, condition, timeout=DEADLINE_S):
        """Spin until ``condition()`` holds; return whether it did before ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def spin_for(self, duration):
        self.spin_until(lambda: False, duration)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def listen(ros_context):
    listeners = []

    def make(rig):
        listener = Listener(ros_context, rig)
        listeners.append(listener)
        return listener

    yield make
    for listener in listeners:
        listener.close()


def squared_envelope_line_ratios(x, fs, centre, line):
    """Line/floor ratios at harmonics 1-3 of ``line`` [Hz] in the squared-envelope spectrum."""
    sos = dsp.butter(4, [centre - 1000.0, centre + 1000.0], btype='bandpass', fs=fs, output='sos')
    envelope = np.abs(dsp.hilbert(dsp.sosfiltfilt(sos, x))) ** 2
    envelope -= envelope.mean()
    power = np.abs(np.fft.rfft(envelope * np.hanning(len(envelope)))) ** 2
    freqs = np.fft.rfftfreq(len(envelope), 1 / fs)
    off_line = (freqs > 20) & (freqs < 1000)
    for k in range(1, 5):
        off_line &= np.abs(freqs - k * line) > 5
    floor = np.median(power[off_line])
    return [power[np.abs(freqs - k * line) <= 1.0].max() / floor for k in (1, 2, 3)]


@pytest.mark.ros
def test_rig_publishes_speed_load_and_vibration_then_stops_on_sigint(start_rig, listen):
    rig = start_rig('frame_id:=rig_frame', 'seed:=3')
    listener = listen(rig)
    expected_types = {
        rig.topic('speed'): ['std_msgs/msg/Float64'],
        rig.topic('load'): ['geometry_msgs/msg/WrenchStamped'],
        rig.topic('vibration'): ['std_msgs/msg/Float64MultiArray'],
    }

    def graph_shows_the_topics():
        graph = dict(listener.node.get_topic_names_and_types())
        return all(graph.get(name) == types for name, types in expected_types.items())

    assert listener.spin_until(graph_shows_the_topics), listener.node.get_topic_names_and_types()
    # 2 s of vibration after the first block (which may be lost) arrived.
    assert listener.spin_until(lambda: len(listener.vibration) >= 41), rig.stderr
    assert listener.speed and listener.load

    # speed: the steady 2000 rpm, in rad/s.
    assert all(m.data == pytest.approx(2000 * RPM, rel=1e-12) for _, m in listener.speed)
    # load: the paper's point within the +-5 % variation, every component
    # scaled alike, frame and stamp from the node clock (system time here).
    for _, m in listener.load:
        assert m.header.frame_id == 'rig_frame'
        scale = m.wrench.force.z / 1000.0
        assert 0.95 - 1e-12 <= scale <= 1.05 + 1e-12
        assert (m.wrench.force.x, m.wrench.force.y) == pytest.approx(
            (200.0 * scale, 200.0 * scale)
        )
        assert (m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z) == (0.0, 0.0, 0.0)
    stamp = listener.load[-1][1].header.stamp
    assert abs(stamp.sec + stamp.nanosec * 1e-9 - time.time()) < 5.0
    # vibration: blocks of 1000 samples, labelled as the monitor expects.
    for _, m in listener.vibration:
        (dim,) = m.layout.dim
        assert (dim.label, dim.size, dim.stride, m.layout.data_offset) == (
            'samples',
            1000,
            1000,
            0,
        )
        assert len(m.data) == 1000
    # Rates: 20 blocks/s (the stream is locked to the clock) and 100 Hz;
    # +-25 % leaves room for a busy 2-core machine.
    blocks = listener.vibration[1:]
    block_rate = (len(blocks) - 1) / (blocks[-1][0] - blocks[0][0])
    assert block_rate == pytest.approx(20.0, rel=0.25)
    speed_window = [t for t, _ in listener.speed if t >= blocks[0][0]]
    speed_rate = (len(speed_window) - 1) / (speed_window[-1] - speed_window[0])
    assert speed_rate == pytest.approx(100.0, rel=0.25)

    # The stream is a faulty bearing's: its squared-envelope spectrum has
    # lines at BPFO (from the model at this point) and its harmonics. Reliable
    # QoS loses nothing once matched, so the 40 blocks after the first one
    # are consecutive. A ratio of 20 is a line (noise bins exceed it with
    # probability 1e-6); this signal gives hundreds.
    x = np.concatenate([np.asarray(m.data) for _, m in blocks[:40]])
    bearing = load_bearing('b218')
    solution = BearingModel(bearing).solve(Load(200.0, 200.0, 1000.0), 2000 * RPM)
    bpfo = defect_frequencies(bearing, 2000 * RPM, solution.loaded_contact_angle).bpfo
    assert min(squared_envelope_line_ratios(x, 20000.0, 4000.0, bpfo)) > 20

    code, seconds = rig.stop(signal.SIGINT)
    assert code == 0, rig.stderr
    assert seconds < 5.0


@pytest.mark.ros
def test_healthy_rig_streams_no_envelope_line(start_rig, listen):
    rig = start_rig('defect_enabled:=false', 'vibration_block_size:=2000')
    listener = listen(rig)
    assert listener.spin_until(lambda: len(listener.vibration) >= 21), rig.stderr
    assert all(len(m.data) == 2000 for _, m in listener.vibration)
    x = np.concatenate([np.asarray(m.data) for _, m in listener.vibration[1:21]])
    bpfo = 6.88 * 2000 / 60
    # No line where BPFO would be (healthy noise bins stay below 20 x floor).
    assert max(squared_envelope_line_ratios(x, 20000.0, 4000.0, bpfo)) < 20
    assert rig.stop(signal.SIGTERM)[0] == 0, rig.stderr


@pytest.mark.ros
def test_ramp_profile_changes_the_speed(start_rig, listen):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    rig = start_rig(
        'speed_profile:=ramp',
        'ramp_start_rpm:=600.0',
        'ramp_end_rpm:=2400.0',
        'ramp_duration_s:=2.0',
        'rate_hz:=50.0',
    )
    listener = listen(rig)

    def speed_is(rpm):
        return lambda: listener.speed and listener.speed[-1][1].data == pytest.approx(rpm * RPM)

    # The start-up ramp began before discovery finished: whatever part of it
    # arrives rises within [600, 2400] rpm and then holds at the end speed.
    assert listener.spin_until(speed_is(2400.0)), rig.stderr
    speeds = np.array([m.data for _, m in listener.speed])
    assert np.all(np.diff(speeds) >= 0)
    assert speeds.min() >= 600 * RPM * (1 - 1e-12)
    # A new ramp (a run-time change restarts it), seen whole now that the
    # rig is connected: down from 2400 to 600 rpm in 2 s.
    client = AsyncParameterClient(listener.node, f'{rig.namespace}/bearing_rig')
    assert client.wait_for_services(timeout_sec=DEADLINE_S)
    mark = len(listener.speed)
    future = client.set_parameters_atomically(
        [Parameter('ramp_start_rpm', value=2400.0), Parameter('ramp_end_rpm', value=600.0)]
    )
    assert listener.spin_until(future.done) and future.result().result.successful
    assert listener.spin_until(speed_is(600.0)), rig.stderr
    times = np.array([t for t, _ in listener.speed[mark:]])
    speeds = np.array([m.data for _, m in listener.speed[mark:]])
    assert np.all(np.diff(speeds) <= 0)
    # The slope is -1800 rpm / 2 s. Receipt times jitter by a few ms against
    # the rig's clock; over the ~1.8 s between 2300 and 700 rpm that is < 1 %,
    # so 10 % leaves room for a busy machine.
    inside = (speeds < 2300 * RPM) & (speeds > 700 * RPM)
    assert np.ptp(times[inside]) > 1.0
    slope = np.polyfit(times[inside], speeds[inside], 1)[0]
    assert slope == pytest.approx(-900 * RPM, rel=0.1)
    assert rig.stop()[0] == 0, rig.stderr


@pytest.mark.ros
def test_speed_and_load_can_change_at_run_time_within_the_schema(start_rig, listen):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    rig = start_rig()
    listener = listen(rig)
    client = AsyncParameterClient(listener.node, f'{rig.namespace}/bearing_rig')
    assert client.wait_for_services(timeout_sec=DEADLINE_S)

    def set_parameters(*parameters):
        future = client.set_parameters(
            [Parameter(name, value=value) for name, value in parameters]
        )
        assert listener.spin_until(future.done)
        return future.result().results

    (result,) = set_parameters(('speed_rpm', 1500.0))
    assert result.successful
    assert listener.spin_until(
        lambda: listener.speed and listener.speed[-1][1].data == pytest.approx(1500 * RPM)
    ), rig.stderr
    (result,) = set_parameters(('speed_profile', 'zigzag'))
    assert not result.successful and 'speed_profile' in result.reason
    (result,) = set_parameters(('seed', 5))  # read-only
    assert not result.successful
    (result,) = set_parameters(('load_variation', 0.0))
    assert result.successful
    (result,) = set_parameters(('force_z', 2000.0))
    assert result.successful
    assert listener.spin_until(
        lambda: listener.load and listener.load[-1][1].wrench.force.z == 2000.0
    )
    assert rig.stop()[0] == 0, rig.stderr


@pytest.mark.ros
def test_duration_ends_the_run_cleanly_with_the_bundled_yaml(start_rig, listen):
    rig = start_rig(
        'duration_s:=1.0', extra_args=('--params-file', str(config_dir() / 'rig.yaml'))
    )
    code = rig.wait(DEADLINE_S)
    assert code == 0, rig.stderr
    assert 'duration_s' in rig.stderr  # the exit is logged


@pytest.mark.parametrize(
    'parameter, name',
    [
        ('rate_hz:=-1.0', 'rate_hz'),  # rclpy's range check
        ('speed_rpm:=2000', 'speed_rpm'),  # an integer for a double
        ('speed_profile:=zigzag', 'speed_profile'),  # the validator
        ('bearing:=no_such_bearing', 'bearing'),  # the bearing loader
        ('defect:=/no/such/defect.yaml', 'defect'),
        ('resonance_hz:=12000.0', 'resonance_hz'),  # above Nyquist at 20 kHz
        ('speed_rmp:=1.0', 'speed_rmp'),  # a typo, not silently ignored
    ],
)
def test_impossible_parameter_exits_nonzero_naming_it(start_rig, parameter, name):
    rig = start_rig(parameter)
    code = rig.wait(DEADLINE_S)
    assert code == 1
    assert f'ERROR: bearing_rig: {name}:' in rig.stderr
