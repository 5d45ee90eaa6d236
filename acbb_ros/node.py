"""``bearing_monitor``: live model predictions on ROS 2 topics (a thin layer over the model).

Topics (relative, so one node per bearing runs under its own namespace):

============== ===================================== ==============================================
topic          type                                  content
============== ===================================== ==============================================
speed (in)     std_msgs/Float64                      inner-ring speed [rad/s], sign = direction
load (in)      geometry_msgs/WrenchStamped           force [N], moment [N m] on the inner ring
vibration (in) std_msgs/Float64MultiArray            acceleration block [m/s^2]
ball_states    sensor_msgs/JointState                ``ball_03/force_outer`` ... (value in position)
stiffness      sensor_msgs/JointState                ``k_x_x`` ... ``k_theta_y_theta_y`` (25)
displacement   sensor_msgs/JointState                ``x y z`` [m], ``theta_x theta_y`` [rad]
signature      sensor_msgs/JointState                frequencies [Hz], means and BPFO harmonics
markers        visualization_msgs/MarkerArray        balls coloured by force, the defect patch
/diagnostics   diagnostic_msgs/DiagnosticArray       solver, inputs, signature status
============== ===================================== ==============================================

JointState is used as ROS's standard *stamped array of named values*: each
value's name says what it is, so PlotJuggler shows ``/ball_states/ball_03/
force_outer/position`` and nobody counts indices. Only ``position`` is filled.
"""

import math
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from .bearing import load_bearing
from .defect import defect_from_mapping
from .errors import AcbbError, ConfigError
from .inputs import InputLimits, load_problem, speed_problem, vibration_problem
from .kinematics import nominal_cage_speed
from .options import ModelOptions
from .signature import defect_signature
from .solver import DOF_NAMES, BearingModel, Load

BALL_QUANTITIES = ('azimuth', 'contact_angle_inner', 'contact_angle_outer', 'force_inner', 'force_outer',
                   'defect_drop')
RPM = 2 * math.pi / 60
DIAGNOSTICS_PERIOD_S = 1.0      # diagnostic aggregators expect about 1 Hz
MARKER_PERIOD_S = 0.1           # 10 Hz is plenty for a 3-D view
WARN_THROTTLE_S = 5.0

# (name, default, description, range) of every parameter; ranges are inclusive.
_DEFECT_DEFAULTS = {'center_azimuth_deg': 270.0, 'axial_width_mm': 3.0, 'angular_length_deg': 4.0,
                    'depth_mm': 0.05, 'offset_mm': 0.0, 'deflection_deg': 0.0}
_PARAMETERS = [
    ('bearing', 'b218', 'bundled bearing name or YAML path', None),
    ('defect_enabled', True, 'model the outer-raceway defect', None),
    *[(f'defect.{k}', v, f'defect geometry: {k} (see config/defects/)', None) for k, v in _DEFECT_DEFAULTS.items()],
    ('model.gyro_sign', 1, 'gyroscopic friction direction: 1 derived, 0 none, -1 opposite', (-1, 1)),
    ('model.include_zp', True, 'keep the axial offset zp of the inner groove centre locus', None),
    ('model.hertz', 'exact', 'Hertz route: exact, brewe_hamrock_1977, hamrock_brewe_1983', None),
    ('model.drop_law', 'flat_sagitta', 'defect drop law: flat_sagitta, concave_exact, curvature_gap', None),
    ('model.drop_direction', 'radial', 'direction of the defect drop: radial, contact_normal', None),
    ('rate_hz', 100.0, 'prediction cycle rate [Hz]', (1.0, 2000.0)),
    ('cycle_trigger', 'timer', "'timer': solve every cycle; 'load': solve on each new load message", None),
    ('input_timeout_s', 0.5, 'inputs older than this are stale [s]', (0.01, 60.0)),
    ('frame_id', 'bearing', 'frame the load must be expressed in', None),
    ('vibration_sample_rate_hz', 20000.0, 'sample rate of the vibration blocks [Hz]', (100.0, 1e6)),
    ('max_speed_rpm', 20000.0, 'speeds above this are rejected [rpm]', (1.0, 1e6)),
    ('max_force_n', 1e6, 'force components above this are rejected [N]', (1.0, 1e9)),
    ('max_moment_nm', 1e4, 'moment components above this are rejected [N m]', (1e-3, 1e7)),
    ('signature.speed_tolerance', 0.02, 'relative speed change that triggers a new signature', (0.0, 1.0)),
    ('signature.load_tolerance', 0.05, 'relative load change that triggers a new signature', (0.0, 1.0)),
    ('recording.enabled', False, 'record inputs and outputs to an MCAP rosbag2 directory', None),
    ('recording.directory', '', 'bag directory (empty: ./acbb_bag_<time>)', None),
    ('recording.topics', ['speed', 'load', 'vibration', 'ball_states', 'stiffness', 'displacement', 'signature',
                          '/diagnostics'], 'topics to record (relative names resolve in the namespace)', None),
    ('recording.max_bytes', 0, 'start a new bag segment after this many bytes (0: never)', (0, 2 ** 62)),
    ('recording.max_duration_s', 0.0, 'start a new segment after this long (0: never) [s]', (0.0, 1e7)),
]
_READ_ONLY = {'recording.enabled', 'recording.directory', 'recording.topics', 'recording.max_bytes',
              'recording.max_duration_s', 'cycle_trigger'}
_RECORDED_TYPES = {
    'speed': 'std_msgs/msg/Float64', 'load': 'geometry_msgs/msg/WrenchStamped',
    'vibration': 'std_msgs/msg/Float64MultiArray', 'ball_states': 'sensor_msgs/msg/JointState',
    'stiffness': 'sensor_msgs/msg/JointState', 'displacement': 'sensor_msgs/msg/JointState',
    'signature': 'sensor_msgs/msg/JointState', 'markers': 'visualization_msgs/msg/MarkerArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}


def build_model(values):
    """BearingModel from parameter values; raises ConfigError naming the parameter."""
    try:
        bearing = load_bearing(values['bearing'])
    except ConfigError as exc:
        raise ConfigError('bearing', str(exc)) from exc
    defect = None
    if values['defect_enabled']:
        mapping = {k: values[f'defect.{k}'] for k in _DEFECT_DEFAULTS}
        try:
            defect = defect_from_mapping(mapping)
        except ConfigError as exc:
            raise ConfigError(f'defect.{exc.key}', str(exc).split(': ', 1)[-1]) from exc
    try:
        options = ModelOptions(**{k.split('.', 1)[1]: values[k] for k in values if k.startswith('model.')})
    except ConfigError as exc:
        raise ConfigError(f'model.{exc.key}', str(exc).split(': ', 1)[-1]) from exc
    return BearingModel(bearing, defect, options)


def check_settings(values):
    """Validate the non-model parameters that ranges alone cannot."""
    if values['cycle_trigger'] not in ('timer', 'load'):
        raise ConfigError('cycle_trigger', f"must be 'timer' or 'load', got {values['cycle_trigger']!r}")
    if not values['frame_id']:
        raise ConfigError('frame_id', 'must not be empty')


class _Counters:
    def __init__(self):
        self.cycles = 0
        self.predictions = 0
        self.failures = 0
        self.rejected = {'speed': 0, 'load': 0, 'vibration': 0}
        self.vibration_blocks = 0
        self.vibration_samples = 0
        self.last_rejection = ''


class BearingMonitor(Node):
    """Solves the bearing model for the latest speed and load and publishes the predictions."""

    def __init__(self, **kwargs):
        super().__init__('bearing_monitor', **kwargs)
        for name, default, description, value_range in _PARAMETERS:
            self.declare_parameter(name, default, _descriptor(name, default, description, value_range))
        self._values = {name: self.get_parameter(name).value for name, *_ in _PARAMETERS}
        check_settings(self._values)
        self._model = build_model(self._values)       # raises ConfigError at start-up
        self._pending = None                           # (model, values) staged by a parameter change
        self._lock = threading.Lock()
        self._limits = self._input_limits(self._values)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._speed = None      # (value [rad/s], receipt time [ns]) of the last accepted message
        self._load = None       # (Load, receipt time [ns])
        # Receipt time [ns] of the newest message of each input if it was rejected, else None.
        self._input_bad = {'speed': None, 'load': None}
        self._new_load = False
        self._cage_angle = 0.0
        self._last_cycle_ns = None
        self._previous = None   # last converged Solution: the warm start
        self._last_solution = None
        self._cycle_time_s = float('nan')
        self._counters = _Counters()
        self._warned = {}

        self._signature = None
        self._signature_job = None
        self._signature_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix='signature')

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(Float64, 'speed', self._on_speed, reliable)
        self.create_subscription(WrenchStamped, 'load', self._on_load, reliable)
        self.create_subscription(Float64MultiArray, 'vibration', self._on_vibration,
                                 QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        self._pub_balls = self.create_publisher(JointState, 'ball_states', reliable)
        self._pub_stiffness = self.create_publisher(JointState, 'stiffness', reliable)
        self._pub_displacement = self.create_publisher(JointState, 'displacement', reliable)
        self._pub_signature = self.create_publisher(JointState, 'signature', latched)
        self._pub_markers = self.create_publisher(MarkerArray, 'markers', reliable)
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', reliable)

        self._timer = self.create_timer(1.0 / self._values['rate_hz'], self._on_timer)
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self._last_markers_ns = 0
        self._ball_names = None
        self._recorder = None
        if self._values['recording.enabled']:
            self._start_recording()
        self.get_logger().info(
            f'monitoring {self._model.bearing.name} ({"defect" if self._model.defect else "healthy"}) '
            f'at {self._values["rate_hz"]:g} Hz, trigger {self._values["cycle_trigger"]}')

    # --- parameters -------------------------------------------------------------------
    @staticmethod
    def _input_limits(values):
        return InputLimits(max_speed=values['max_speed_rpm'] * RPM, max_force=values['max_force_n'],
                           max_moment=values['max_moment_nm'])

    def _on_set_parameters(self, parameters):
        candidate = dict(self._values)
        for p in parameters:
            if p.name in _READ_ONLY and p.value != self._values.get(p.name):
                return SetParametersResult(successful=False, reason=f'{p.name} can only be set at start-up')
            candidate[p.name] = p.value
        try:
            check_settings(candidate)
            model = build_model(candidate)
        except AcbbError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._pending = (model, candidate)    # applied atomically at the next cycle
        return SetParametersResult(successful=True)

    def _apply_pending(self):
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return
        model, values = pending
        rate_changed = values['rate_hz'] != self._values['rate_hz']
        self._model, self._values = model, values
        self._limits = self._input_limits(values)
        self._previous = None            # a new model: cold start
        self._signature = None           # and a new signature
        if rate_changed:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / values['rate_hz'], self._on_timer)
        self.get_logger().info('parameters applied')

    # --- inputs --------------------------------------------------------------------
    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def _reject(self, which, reason):
        self._counters.rejected[which] += 1
        self._counters.last_rejection = f'{which}: {reason}'
        if which in self._input_bad:
            self._input_bad[which] = self._now_ns()
        self._warn(which, f'rejected {which}: {reason}')

    def _warn(self, key, text):
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= WARN_THROTTLE_S:
            self._warned[key] = now
            self.get_logger().warning(text)

    def _on_speed(self, msg):
        problem = speed_problem(msg.data, self._limits)
        if problem:
            self._reject('speed', problem)
            return
        self._speed = (float(msg.data), self._now_ns())
        self._input_bad['speed'] = None

    def _on_load(self, msg):
        if msg.header.frame_id != self._values['frame_id']:
            self._reject('load', f"frame_id {msg.header.frame_id!r} is not {self._values['frame_id']!r}")
            return
        f, m = msg.wrench.force, msg.wrench.torque
        problem = load_problem((f.x, f.y, f.z), (m.x, m.y, m.z), self._model.bearing.free_contact_angle,
                               self._limits)
        if problem:
            self._reject('load', problem)
            return
        self._load = (Load(f.x, f.y, f.z, m.x, m.y), self._now_ns())
        self._input_bad['load'] = None
        self._new_load = True
        if self._values['cycle_trigger'] == 'load':
            self._cycle()

    def _on_vibration(self, msg):
        dims = msg.layout.dim
        problem = vibration_problem(msg.data, dims[0].size if dims else None, self._limits)
        if problem:
            self._reject('vibration', problem)
            return
        self._counters.vibration_blocks += 1
        self._counters.vibration_samples += len(msg.data)

    def _input_state(self, now_ns):
        """'ok', 'missing', 'stale' or 'rejected', with the ages of the inputs [s]."""
        ages = {}
        for name, value in (('speed', self._speed), ('load', self._load)):
            ages[name] = math.inf if value is None else (now_ns - value[1]) * 1e-9
        timeout = self._values['input_timeout_s']
        rejected_recently = any(t is not None and (now_ns - t) * 1e-9 <= timeout for t in self._input_bad.values())
        if rejected_recently:            # say why there is no prediction rather than just "stale"
            state = 'rejected'
        elif self._speed is None or self._load is None:
            state = 'missing'
        elif max(ages.values()) > timeout:
            state = 'stale'
        elif any(t is not None for t in self._input_bad.values()):
            state = 'rejected'           # the newest message was bad and nothing good came since
        else:
            state = 'ok'
        return state, ages

    # --- the cycle -------------------------------------------------------------------
    def _on_timer(self):
        if self._values['cycle_trigger'] == 'timer':
            self._cycle()
        else:
            self._apply_pending()

    def _cycle(self):
        started = time.perf_counter()
        self._apply_pending()
        now_ns = self._now_ns()
        self._counters.cycles += 1
        state, _ = self._input_state(now_ns)
        speed = self._speed[0] if self._speed else 0.0
        if self._last_cycle_ns is not None:
            dt = max(0.0, (now_ns - self._last_cycle_ns) * 1e-9)
            self._cage_angle = math.fmod(self._cage_angle + nominal_cage_speed(self._model.bearing, speed) * dt,
                                         2 * math.pi)
        self._last_cycle_ns = now_ns
        if state != 'ok':
            self._last_solution = None
            return
        load = self._load[0]
        solution = self._model.solve(load, speed, self._cage_angle, initial=self._previous)
        self._cycle_time_s = time.perf_counter() - started
        self._last_solution = solution
        if not solution.converged:
            self._counters.failures += 1
            self._previous = None        # next cycle starts cold
            self._warn('solver', f'solver did not converge ({solution.iterations} evaluations, '
                                 f'residual {solution.residual_norm:.3g})')
            return
        self._previous = solution
        self._counters.predictions += 1
        stamp = self.get_clock().now().to_msg()
        self._publish_solution(solution, stamp, now_ns)
        self._update_signature(load, speed)

    def _publish_solution(self, s, stamp, now_ns):
        frame = self._values['frame_id']
        if self._ball_names is None or len(self._ball_names) != len(s.azimuth) * len(BALL_QUANTITIES):
            self._ball_names = [f'ball_{j + 1:02d}/{q}' for j in range(len(s.azimuth)) for q in BALL_QUANTITIES]
        values = np.stack([getattr(s, q) for q in BALL_QUANTITIES], -1).ravel()
        self._pub_balls.publish(_named(stamp, frame, self._ball_names, values))
        self._pub_stiffness.publish(_named(stamp, frame, _STIFFNESS_NAMES, s.stiffness.ravel()))
        self._pub_displacement.publish(_named(stamp, frame, DOF_NAMES, s.displacement))
        if now_ns - self._last_markers_ns >= MARKER_PERIOD_S * 1e9:
            self._last_markers_ns = now_ns
            self._pub_markers.publish(self._markers(s, stamp, frame))

    # --- signature -----------------------------------------------------------------
    def _update_signature(self, load, speed):
        job = self._signature_job
        if job is not None:
            if not job.done():
                return
            self._signature_job = None
            try:
                model, signature = job.result()
            except Exception as exc:     # a failed background sweep must not stop the node
                self._warn('signature', f'signature failed: {exc}')
                return
            if model is self._model and signature.converged:
                self._signature = signature
                self._pub_signature.publish(_named(self.get_clock().now().to_msg(), self._values['frame_id'],
                                                   *zip(*signature.summary().items())))
        if self._model.defect is None or not self._signature_outdated(load, speed):
            return
        model = self._model
        self._signature_job = self._signature_pool.submit(lambda: (model, defect_signature(model, load, speed)))

    def _signature_outdated(self, load, speed):
        s = self._signature
        if s is None:
            return True
        speed_tol = self._values['signature.speed_tolerance']
        load_tol = self._values['signature.load_tolerance']
        if abs(speed - s.speed) > speed_tol * max(abs(s.speed), 1.0):
            return True
        scale = max(np.linalg.norm(s.load.vector[:3]), 1.0)
        return np.linalg.norm(load.vector - s.load.vector) > load_tol * scale

    # --- markers and diagnostics --------------------------------------------------
    def _markers(self, s, stamp, frame):
        b = self._model.bearing
        array = MarkerArray()
        peak = max(float(s.force_outer.max()), 1e-9)
        for j, (phi, force) in enumerate(zip(s.azimuth, s.force_outer)):
            m = Marker()
            m.header.stamp, m.header.frame_id = stamp, frame
            m.ns, m.id, m.type, m.action = 'balls', j, Marker.SPHERE, Marker.ADD
            m.pose.position.x = b.pitch_diameter / 2 * math.cos(phi)
            m.pose.position.y = b.pitch_diameter / 2 * math.sin(phi)
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = b.ball_diameter
            share = float(force) / peak           # blue (unloaded) to red (most loaded)
            m.color.r, m.color.g, m.color.b, m.color.a = share, 0.2, 1.0 - share, 1.0
            m.lifetime = Duration(sec=1)
            array.markers.append(m)
        d = self._model.defect
        if d is not None:
            m = Marker()
            m.header.stamp, m.header.frame_id = stamp, frame
            m.ns, m.id, m.type, m.action = 'defect', 0, Marker.CUBE, Marker.ADD
            radius = b.outer_raceway_radius
            m.pose.position.x = radius * math.cos(d.center_azimuth)
            m.pose.position.y = radius * math.sin(d.center_azimuth)
            m.pose.position.z = d.offset
            m.pose.orientation.z = math.sin(d.center_azimuth / 2)
            m.pose.orientation.w = math.cos(d.center_azimuth / 2)
            m.scale.x = max(d.depth, 1e-4)
            m.scale.y = radius * d.angular_length
            m.scale.z = d.axial_width
            m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.6, 0.0, 0.9
            m.lifetime = Duration(sec=1)
            array.markers.append(m)
        return array

    def _publish_diagnostics(self):
        now_ns = self._now_ns()
        state, ages = self._input_state(now_ns)
        c = self._counters
        name = self.get_fully_qualified_name()
        hardware = self._model.bearing.name
        inputs = DiagnosticStatus(name=f'{name}: inputs', hardware_id=hardware)
        inputs.level, inputs.message = {
            'ok': (DiagnosticStatus.OK, 'inputs fresh'),
            'missing': (DiagnosticStatus.STALE, 'waiting for speed and load'),
            'stale': (DiagnosticStatus.STALE, 'inputs stale'),
            'rejected': (DiagnosticStatus.WARN, f'latest input rejected: {c.last_rejection}'),
        }[state]
        if state == 'ok' and any(c.rejected.values()):
            inputs.level, inputs.message = DiagnosticStatus.OK, f'inputs fresh (last rejection: {c.last_rejection})'
        inputs.values = _key_values({
            'speed_age_s': ages['speed'], 'load_age_s': ages['load'],
            'rejected_speed': c.rejected['speed'], 'rejected_load': c.rejected['load'],
            'rejected_vibration': c.rejected['vibration'], 'vibration_blocks': c.vibration_blocks,
            'vibration_samples': c.vibration_samples, 'last_rejection': c.last_rejection})

        solver = DiagnosticStatus(name=f'{name}: solver', hardware_id=hardware)
        s = self._last_solution
        if state != 'ok':
            solver.level, solver.message = DiagnosticStatus.STALE, 'no prediction: inputs not usable'
        elif s is not None and not s.converged:
            solver.level, solver.message = DiagnosticStatus.ERROR, 'solver did not converge'
        else:
            solver.level, solver.message = DiagnosticStatus.OK, 'converged'
        solver.values = _key_values({
            'converged': None if s is None else bool(s.converged),
            'iterations': None if s is None else s.iterations,
            'residual_norm': None if s is None else s.residual_norm,
            'cycle_time_ms': self._cycle_time_s * 1e3, 'cycles': c.cycles, 'predictions': c.predictions,
            'failures': c.failures, 'cage_angle_deg': math.degrees(self._cage_angle)})
        statuses = [inputs, solver]
        if self._model.defect is not None:
            sig = DiagnosticStatus(name=f'{name}: signature', hardware_id=hardware)
            if self._signature is None:
                sig.level, sig.message = (DiagnosticStatus.STALE if state != 'ok' else DiagnosticStatus.OK,
                                          'not computed yet')
            else:
                sig.level, sig.message = DiagnosticStatus.OK, 'current'
                sig.values = _key_values({'bpfo_hz': self._signature.frequencies.bpfo,
                                          'pass_frequency_hz': self._signature.pass_frequency})
            statuses.append(sig)
        if self._recorder is not None:
            rec = DiagnosticStatus(name=f'{name}: recording', hardware_id=hardware, level=DiagnosticStatus.OK,
                                   message=f'recording to {self._recording_directory}')
            rec.values = _key_values({'messages': sum(self._recorder.message_counts.values())})
            statuses.append(rec)
        array = DiagnosticArray(status=statuses)
        array.header.stamp = self.get_clock().now().to_msg()
        self._pub_diagnostics.publish(array)

    # --- recording ---------------------------------------------------------------
    def _start_recording(self):
        from .recording import BagRecorder, attach_recorder
        directory = self._values['recording.directory'] or time.strftime('acbb_bag_%Y%m%d_%H%M%S')
        topics = {}
        for topic in self._values['recording.topics']:
            msgtype = _RECORDED_TYPES.get(topic)
            if msgtype is None:
                raise ConfigError('recording.topics', f'cannot record {topic!r} (known: {", ".join(_RECORDED_TYPES)})')
            topics[self.resolve_topic_name(topic)] = msgtype
        self._recording_directory = directory
        self._recorder = BagRecorder(directory, topics,
                                     max_bytes=self._values['recording.max_bytes'] or None,
                                     max_duration_s=self._values['recording.max_duration_s'] or None)
        self._recording_subscriptions = attach_recorder(self, self._recorder, list(topics))
        self.get_logger().info(f'recording {len(topics)} topics to {directory}')

    def close(self):
        """Stop background work and close the recording cleanly."""
        self._signature_pool.shutdown(wait=False, cancel_futures=True)
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None


_STIFFNESS_NAMES = [f'k_{a}_{b}' for a in DOF_NAMES for b in DOF_NAMES]


def _named(stamp, frame, names, values):
    msg = JointState()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    return msg


def _key_values(mapping):
    out = []
    for key, value in mapping.items():
        if isinstance(value, float):
            text = f'{value:.6g}'
        elif value is None:
            text = ''
        else:
            text = str(value)
        out.append(KeyValue(key=key, value=text))
    return out


def _descriptor(name, default, description, value_range):
    d = ParameterDescriptor(description=description, read_only=False)
    if isinstance(default, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if value_range:
            d.integer_range = [IntegerRange(from_value=int(value_range[0]), to_value=int(value_range[1]), step=1)]
    elif isinstance(default, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if value_range:
            d.floating_point_range = [FloatingPointRange(from_value=float(value_range[0]),
                                                         to_value=float(value_range[1]), step=0.0)]
    elif isinstance(default, list):
        d.type = ParameterType.PARAMETER_STRING_ARRAY
    else:
        d.type = ParameterType.PARAMETER_STRING
    return d


def main(argv=None):
    args = sys.argv if argv is None else argv
    rclpy.init(args=args)
    node = None
    try:
        node = BearingMonitor()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except AcbbError as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    except rclpy.exceptions.InvalidParameterValueException as exc:
        print(f'ERROR: {exc}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
