"""``bearing_monitor``: live model predictions on ROS 2 topics (a thin layer over the model).

Topics (relative, so one node per bearing runs under its own namespace):

============== =============================== =================================================
topic          type                            content
============== =============================== =================================================
speed (in)     std_msgs/Float64                inner-ring speed [rad/s], sign = direction
joint_states   sensor_msgs/JointState          instead of speed when ``speed_joint`` is set:
(in)                                           that joint's velocity [rad/s]
load (in)      geometry_msgs/WrenchStamped     force [N], moment [N m] on the inner ring; an
                                               empty frame_id is taken as ``frame_id``
                                               (``accept_empty_frame_id``); none is needed
                                               with ``static_load.enabled``
vibration (in) std_msgs/Float64MultiArray      acceleration block [m/s^2]; Float32MultiArray
                                               with ``vibration_type: float32``
ball_states    sensor_msgs/JointState          ``ball_03/force_outer`` ... (value in position)
stiffness      sensor_msgs/JointState          ``k_x_x`` ... ``k_theta_y_theta_y`` (25)
displacement   sensor_msgs/JointState          ``x y z`` [m], ``theta_x theta_y`` [rad]
signature      sensor_msgs/JointState          frequencies [Hz], means and BPFO harmonics
fault          sensor_msgs/JointState          diagnosis: level, indicator, matched vs predicted
markers        visualization_msgs/MarkerArray  balls coloured by force, the defect patch
/diagnostics   diagnostic_msgs/DiagnosticArray solver, inputs, signature status
============== =============================== =================================================

JointState is used as ROS's standard *stamped array of named values*: each
value's name says what it is, so PlotJuggler shows ``/ball_states/ball_03/
force_outer/position`` and nobody counts indices. Only ``position`` is filled.
"""

import math
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import rclpy
import rclpy.time
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, Float64, Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from acbb_ros.bag.cdr import JointStateEncoder, decode_wrench_stamped
from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.monitor.contract import PUBLISHED_TYPES, RECORDED_TYPES
from acbb_ros.monitor.core import ERROR, OK, WARN, MonitorCore, status_texts
from acbb_ros.monitor.contract import JOINT_STATES_TOPIC
from acbb_ros.monitor.rates import RATE_INPUTS, RateCounter, rate_status
from acbb_ros.monitor.settings import NODE_SETTINGS, SETTINGS, VIBRATION_TYPES
from acbb_ros.ros.entry import close_node, run_process
from acbb_ros.ros.drain import MAX_DRAIN, drain
from acbb_ros.ros.params import changed_values, declare_settings
from acbb_ros.ros.qos import input_profile, output_profile, overridable

MARKER_PERIOD_S = 0.1  # 10 Hz is plenty for a 3-D view
WARN_THROTTLE_S = 5.0
#: Timer period in load-trigger mode [s]: there the timer only applies staged parameter
#: changes (each load's cycle applies them first anyway), so 10 Hz is soon enough when no
#: load comes, and a host of 16 monitors is spared 1600 executor wake-ups a second.
PENDING_PERIOD_S = 0.1


def timer_period_s(values):
    """Period of the cycle timer [s]: 1 / ``rate_hz``, or :data:`PENDING_PERIOD_S` at most."""
    period = 1.0 / values['rate_hz']
    return period if values['cycle_trigger'] == 'timer' else max(period, PENDING_PERIOD_S)


def recorded_types(values):
    """Return the topics the node can record and their types, for its input settings."""
    types = dict(RECORDED_TYPES)
    types['vibration'] = VIBRATION_TYPES[values['vibration_type']]
    if values['speed_joint']:
        del types['speed']
        types = {JOINT_STATES_TOPIC: 'sensor_msgs/msg/JointState', **types}
    return types


class BearingMonitor(Node):
    """ROS wrapper of :class:`MonitorCore`: parameters, topics, timers, recording."""

    def __init__(self, **kwargs):
        super().__init__('bearing_monitor', **kwargs)
        self._configure()
        self._activate()

    # --- set-up in two steps (the managed variant runs them as lifecycle transitions) ---
    def _configure(self):
        """Declare and check the parameters, build the model; ConfigError names a bad one."""
        if not getattr(self, '_declared', False):
            self._values = declare_settings(self, NODE_SETTINGS)  # ConfigError naming a bad one
            self._declared = True
            self.add_on_set_parameters_callback(self._on_set_parameters)
        else:  # configured again after a cleanup: the parameters as they are now
            self._values = {
                s.name: s.check(self.get_parameter(s.name).value) for s in NODE_SETTINGS
            }
        self._core = MonitorCore({name: self._values[name] for name in SETTINGS.names})
        self._pending = None  # (model, settings, parameter values) staged by a parameter change
        self._lock = threading.Lock()
        self._cycle_time_s = float('nan')
        self._warned = {}
        self._jobs = {}  # kind -> (Future of a background job, stamp [ns] of its result)
        # Output stamps (see _output_stamp_ns): the header stamp of the newest accepted
        # load, and the node time the newest accepted vibration block arrived [ns].
        self._load_stamp_ns = None
        self._vibration_ns = None
        # One worker: the signature sweep and the diagnosis must not stall the cycle.
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='acbb-worker')
        self._recorder = None
        self._activations = 0

    def _activate(self):
        """Subscribe, publish, start the timers and the recording."""
        self._create_inputs()
        self._outputs = {
            topic: self.create_publisher(JointState, topic, output_profile(topic))
            for topic in ('ball_states', 'stiffness', 'displacement', 'signature', 'fault')
        }
        self._pub_markers = self.create_publisher(
            MarkerArray, 'markers', output_profile('markers')
        )
        self._pub_diagnostics = self.create_publisher(
            DiagnosticArray, '/diagnostics', output_profile('/diagnostics')
        )
        self._foxglove = None
        if self._values['foxglove.enabled']:
            self._serve_foxglove()

        self._timer = self.create_timer(timer_period_s(self._values), self._on_timer)
        self._rates = RateCounter(self._now_ns())  # messages per input, per period
        self._diagnostics_timer = self.create_timer(
            self._values['diagnostics.period_s'], self._publish_diagnostics
        )
        self._last_markers_ns = 0
        if self._values['diagnosis.enabled']:
            # Import the diagnosis now: importing it in the worker at the first diagnosis
            # (~0.2 s) would hold the interpreter while inputs queue up.
            import acbb_ros.diagnosis.fault  # noqa: F401
        if self._values['recording.enabled']:
            self._start_recording()
        self._activations += 1
        model = self._core.model
        self.get_logger().info(
            f'monitoring {model.bearing.name} ({"defect" if model.defect else "healthy"}) '
            f'at {self._values["rate_hz"]:g} Hz, trigger {self._values["cycle_trigger"]}'
        )

    def _create_inputs(self):
        """Subscribe to the inputs: sensor-data compatible, ``qos_overrides`` honoured."""
        self._inputs = []
        # The speed from a drive's JointState (speed_joint) or a Float64; the vibration as
        # Float64MultiArray or Float32MultiArray (vibration_type): one type per subscription.
        speed = (
            (JOINT_STATES_TOPIC, JointState, self._on_joint_state)
            if self._values['speed_joint']
            else ('speed', Float64, self._on_speed)
        )
        vibration = (
            Float32MultiArray if self._values['vibration_type'] == 'float32' else Float64MultiArray
        )
        # The load as CDR bytes (raw), read with the project's decoder (_on_load_raw): rclpy's
        # WrenchStamped objects cost ~65 us a message, a host takes 1600 of them a second.
        for role, (topic, msg_type, callback), raw in (
            ('speed', speed, False),
            ('load', ('load', WrenchStamped, self._on_load_burst), True),
            ('vibration', ('vibration', vibration, self._on_vibration), False),
        ):
            self._inputs.append(
                self.create_subscription(
                    msg_type,
                    topic,
                    callback,
                    input_profile(role),
                    qos_overriding_options=overridable(),
                    raw=raw,
                )
            )
        self._load_subscription = self._inputs[1]

    # --- parameters -------------------------------------------------------------------
    def _on_set_parameters(self, parameters):
        if self._core is None:  # the managed node, unconfigured: checked at configure
            return SetParametersResult(successful=True)
        with self._lock:  # build on a change still waiting for the next cycle, if any
            candidate = dict(self._pending[2] if self._pending else self._values)
        for p in parameters:
            if p.name not in NODE_SETTINGS:
                continue  # rclpy's own (use_sim_time, qos_overrides.*)
            if not NODE_SETTINGS[p.name].dynamic and p.value != self._values.get(p.name):
                return SetParametersResult(
                    successful=False, reason=f'{p.name} can only be set at start-up'
                )
        try:
            candidate.update(changed_values(NODE_SETTINGS, parameters))
            model, settings = self._core.reconfigure(
                {name: candidate[name] for name in SETTINGS.names}
            )
        except AcbbError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._pending = (model, settings, candidate)  # applied atomically at the next cycle
        return SetParametersResult(successful=True)

    def _apply_pending(self):
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return
        model, settings, values = pending
        rate_changed = timer_period_s(values) != timer_period_s(self._values)
        self._core.apply(model, settings)
        self._values = values
        if rate_changed:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(timer_period_s(values), self._on_timer)
        self.get_logger().info('parameters applied')

    # --- inputs --------------------------------------------------------------------
    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def _warn(self, key, text):
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= WARN_THROTTLE_S:
            self._warned[key] = now
            self.get_logger().warning(text)

    def _notices(self):
        for text in self._core.take_notices():
            self.get_logger().warning(text)

    def _on_speed(self, msg):
        self._rates.count('speed')
        problem = self._core.on_speed(msg.data, self._now_ns())
        if problem:
            self._warn('speed', f'rejected speed: {problem}')

    def _on_joint_state(self, msg):
        self._rates.count('speed')
        problem = self._core.on_joint_state(msg.name, msg.velocity, self._now_ns())
        if problem:
            self._warn('speed', f'rejected speed: {problem}')
        self._notices()

    #: When DDS received the load being handled [ns, system clock] (a host's cycle timing).
    _load_received_ns = None

    def _on_load_burst(self, raw, info):
        # Take the loads queued behind this one too: one executor dispatch per burst, so a
        # flood of loads cannot starve the cycle and the recorder (each is still checked).
        # In a host the batcher takes them, one per monitor and batch.
        self._on_load_raw(raw, info)
        if self.cycle_batcher is None:
            self._take_loads()

    def _take_loads(self, limit=MAX_DRAIN):
        """Handle up to ``limit`` loads waiting on the load subscription; return how many."""
        return drain(self._load_subscription, self._on_load_raw, limit)

    def _on_load_raw(self, raw, info):
        """Handle a load's CDR bytes: decoded here, checked as every load is (:meth:`_on_load`)."""
        self._load_received_ns = info.get('received_timestamp') if isinstance(info, dict) else None
        fields = decode_wrench_stamped(raw)
        if fields is None:  # not little-endian plain CDR, or not parsed: rclpy's deserializer
            self._on_load(deserialize_message(bytes(raw), WrenchStamped))
        else:
            self._on_load_fields(*fields)

    def _on_load(self, msg):
        """Handle a WrenchStamped message (a test's, or one that needed rclpy's decoding)."""
        f, m, stamp = msg.wrench.force, msg.wrench.torque, msg.header.stamp
        self._on_load_fields(
            msg.header.frame_id,
            (f.x, f.y, f.z),
            (m.x, m.y, m.z),
            stamp.sec * 1_000_000_000 + stamp.nanosec,
        )

    def _on_load_fields(self, frame_id, force, moment, header_ns):
        """
        Take one load: frame, force [N], moment [N m], header stamp [ns]; checked by the core.

        A negative stamp (``sec`` < 0) counts as unset, as a zero one does.
        """
        self._rates.count('load')
        # In load-trigger mode each load is solved for the instant it was measured: its
        # stamp is the cycle time, so a replay of the bag reproduces the outputs exactly.
        stamp_ns = header_ns if self._values['cycle_trigger'] == 'load' else None
        changes = self._core.counters.time_base_changes
        problem = self._core.on_load(frame_id, force, moment, self._now_ns(), stamp_ns)
        if self._core.counters.time_base_changes != changes:
            self.get_logger().warning('load stamps stepped: accepted as the new time base')
        if problem:
            self._warn('load', f'rejected load: {problem}')
            return
        self._load_stamp_ns = header_ns if header_ns > 0 else None
        if stamp_ns is not None:
            self._cycle(stamp_ns)
        self._notices()

    def _on_vibration(self, msg, info):
        self._rates.count('vibration')
        dims = msg.layout.dim
        now_ns = self._now_ns()
        faults = self._core.sensor_faults
        problem = self._core.on_vibration(msg.data, dims[0].size if dims else None, now_ns)
        if problem:
            self._warn('vibration', f'rejected vibration: {problem}')
        else:
            self._vibration_ns = self._sent_ns(info, now_ns)  # the end of the window
            if self._core.sensor_faults != faults:
                self._warn('sensor', f'vibration sensor fault: {self._core.sensor_fault[0]}')

    def _sent_ns(self, info, now_ns):
        """
        When a message was sent [ns]: its DDS source timestamp, on the system clock.

        A block's last sample is about that old, however long the executor took
        to take it in; with ``use_sim_time`` the node clock is another clock, so
        ``now_ns`` (the node time it was taken in) stands in.
        """
        sent = info.get('source_timestamp') if isinstance(info, dict) else None
        if not sent or self.get_clock().ros_time_is_active:
            return now_ns
        return int(sent)

    # --- the cycle -------------------------------------------------------------------
    def _on_timer(self):
        if self._values['cycle_trigger'] == 'timer':
            self._cycle()
        else:
            self._apply_pending()

    #: A :class:`~acbb_ros.ros.monitor_host.CycleBatcher` shared by the monitors of one host
    #: (their cycles' solves batched), or None: each cycle solved at once.
    cycle_batcher = None

    def _cycle(self, at_ns=None):
        started = time.perf_counter()
        if self.cycle_batcher is not None and self._pending is not None:
            self.cycle_batcher.flush()  # the cycles begun so far are solved with the old model
        self._apply_pending()
        now_ns = self._now_ns() if at_ns is None else at_ns
        if self.cycle_batcher is not None:
            self.cycle_batcher.cycle(self, now_ns)
            return
        result = self._core.cycle(now_ns)
        self._publish_cycle(result, now_ns, time.perf_counter() - started)

    def _publish_cycle(self, result, now_ns, cycle_time_s):
        """Publish a finished cycle's records (and markers), warn of a failure, start jobs."""
        if result.solution is None:
            return
        self._cycle_time_s = cycle_time_s
        s = result.solution
        if result.records is None:
            self._warn(
                'solver',
                f'no result: {self._core.solution_problem} ({s.iterations} evaluations, '
                f'residual {s.residual_norm:.3g})',
            )
            return
        stamp_ns = self._output_stamp_ns(now_ns)
        stamp = None  # the builtin_interfaces Time, made only for a message object
        frame = self._values['frame_id']
        for topic, (names, values) in result.records.items():
            publisher = self._outputs[topic]
            if self._heard(publisher):
                if stamp is None and getattr(self, '_foxglove', None) is not None:
                    stamp = rclpy.time.Time(nanoseconds=stamp_ns).to_msg()
                publisher.publish(self._joint_state(topic, stamp, stamp_ns, names, values))
        if now_ns - self._last_markers_ns >= MARKER_PERIOD_S * 1e9:
            self._last_markers_ns = now_ns
            if self._heard(self._pub_markers):
                stamp = stamp or rclpy.time.Time(nanoseconds=stamp_ns).to_msg()
                self._pub_markers.publish(self._markers(s, stamp, frame))
        self._update_jobs()

    def _heard(self, publisher):
        """
        Whether a volatile output is worth encoding and publishing: it has a subscriber.

        A message no subscription is matched to reaches nobody (volatile: no
        late joiner gets it either), so it is not built. The recording is a
        subscription of this node, so a recorded topic is always published; with
        the Foxglove mirror every output is (its clients are not DDS readers).
        """
        if getattr(self, '_foxglove', None) is not None:
            return True
        return publisher.get_subscription_count() > 0

    #: {(topic, frame, names): JointStateEncoder} of the cycle's outputs (see _joint_state).
    _encoders = None

    def _joint_state(self, topic, stamp, stamp_ns, names, values):
        """Return a cycle output: CDR bytes (publish_raw), or a JointState for the Foxglove mirror.

        Building a JointState of 96 names and letting rclpy convert it costs
        about as much as the batched solve in a host of many monitors; the
        bytes are a template with the stamp and values replaced
        (:class:`~acbb_ros.bag.cdr.JointStateEncoder`, the same bytes as the
        general serializer). The Foxglove mirror serializes message objects.
        """
        frame = self._values['frame_id']
        if getattr(self, '_foxglove', None) is not None:
            return _named(stamp, frame, names, values)
        if self._encoders is None:
            self._encoders = {}
        key = (topic, frame, names if isinstance(names, tuple) else tuple(names))
        encoder = self._encoders.get(key)
        if encoder is None:
            encoder = self._encoders[key] = JointStateEncoder(frame, key[2])
        return encoder.encode(stamp_ns, values)

    def _update_jobs(self):
        """Finish and start the background jobs: the signature sweep, the vibration diagnosis."""
        now_ns = self._now_ns()  # one clock reading for the whole pass (run every cycle)
        for kind, accept, topic in (
            ('signature', self._core.accept_signature, 'signature'),
            ('diagnosis', self._core.accept_diagnosis, 'fault'),
        ):
            job, stamp_ns = self._jobs.get(kind, (None, None))
            if job is not None:
                if not job.done():
                    continue
                del self._jobs[kind]
                try:
                    record = accept(*job.result())
                except Exception as exc:  # a failed background job must not stop the node
                    self._warn(kind, f'{kind} failed: {exc}')
                    record = None
                if record is not None:
                    stamp = rclpy.time.Time(nanoseconds=stamp_ns).to_msg()
                    self._outputs[topic].publish(_named(stamp, self._values['frame_id'], *record))
            work = (
                self._core.signature_job()
                if kind == 'signature'
                else self._core.diagnosis_job(now_ns)
            )
            if work is not None:
                # The signature describes the operating point (the newest load) it is
                # computed for; the verdict, the window that ends with the newest block.
                stamp_ns = (
                    self._output_stamp_ns(now_ns)
                    if kind == 'signature'
                    else (self._vibration_ns or now_ns)
                )
                self._jobs[kind] = (self._worker.submit(work), stamp_ns)
        if 'diagnosis' not in self._jobs:
            withdrawn = self._core.withdrawn_verdict(now_ns)
            if withdrawn is not None:  # the sensor failed: `fault` (latched) says 'not assessed'
                stamp = rclpy.time.Time(nanoseconds=now_ns).to_msg()
                self._outputs['fault'].publish(_named(stamp, self._values['frame_id'], *withdrawn))

    def _output_stamp_ns(self, cycle_ns):
        """
        Stamp of a prediction made at ``cycle_ns`` [ns]: the stamp of the load it solved.

        In load-trigger mode the cycle time is that stamp; in timer mode every
        cycle solves the newest accepted load, so its header stamp is used (the
        cycle time when the load carries none).
        """
        if self._values['cycle_trigger'] == 'load' or self._load_stamp_ns is None:
            return cycle_ns
        return self._load_stamp_ns

    # --- markers and diagnostics --------------------------------------------------
    #: (model, MarkerArray, ball markers) made for that model: the markers are reused, only
    #: their stamps, ball positions and colours change (building 17 Marker objects at 10 Hz
    #: cost about as much as the solve in a host of many monitors).
    _marker_cache = None

    def _markers(self, s, stamp, frame):
        model = self._core.model
        if self._marker_cache is None or self._marker_cache[0] is not model:
            self._marker_cache = (model, *self._new_markers(model, len(s.azimuth)))
        _, array, balls = self._marker_cache
        half_pitch = model.bearing.pitch_diameter / 2
        peak = max(float(s.force_outer.max()), 1e-9)
        for m, phi, force in zip(balls, s.azimuth.tolist(), s.force_outer.tolist(), strict=True):
            m.pose.position.x = half_pitch * math.cos(phi)
            m.pose.position.y = half_pitch * math.sin(phi)
            share = force / peak  # blue (unloaded) to red (most loaded)
            m.color.r, m.color.b = share, 1.0 - share
        for m in array.markers:
            m.header.stamp, m.header.frame_id = stamp, frame
        return array

    @staticmethod
    def _new_markers(model, ball_count):
        """Build the MarkerArray of ``model`` (balls, then the defect patch), and its balls."""
        b = model.bearing
        array = MarkerArray()
        for j in range(ball_count):
            m = Marker()
            m.ns, m.id, m.type, m.action = 'balls', j, Marker.SPHERE, Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = b.ball_diameter
            m.color.g, m.color.a = 0.2, 1.0
            m.lifetime = Duration(sec=1)
            array.markers.append(m)
        balls = list(array.markers)
        d = model.defect
        if d is not None:
            m = Marker()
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
        return array, balls

    def _publish_diagnostics(self):
        name = self.get_fully_qualified_name()
        hardware = self._values['hardware_id'] or self.get_namespace()
        now_ns = self._now_ns()
        statuses = [
            DiagnosticStatus(
                level=bytes([st.level]),
                name=f'{name}: {st.suffix}',
                message=st.message,
                hardware_id=hardware,
                values=_key_values(st.values),
            )
            for st in [
                *self._core.statuses(now_ns, self._cycle_time_s),
                self._rate_status(now_ns),
            ]
        ]
        if self._recorder is not None:
            level, message, values = recording_status(
                self._recorder.health, self._recording_directory, self._min_free_bytes
            )
            statuses.append(
                DiagnosticStatus(
                    level=bytes([level]),
                    name=f'{name}: recording',
                    hardware_id=hardware,
                    message=message,
                    values=_key_values(values),
                )
            )
        array = DiagnosticArray(status=statuses)
        array.header.stamp = self.get_clock().now().to_msg()
        self._pub_diagnostics.publish(array)

    def _rate_status(self, now_ns):
        """Return the ``input rates`` status: messages per input since the last diagnostics."""
        counts, elapsed_s = self._rates.take(now_ns)
        expected = {
            role: self._values[f'diagnostics.expected_rate.{role}_hz'] for role in RATE_INPUTS
        }
        if self._values['static_load.enabled']:
            expected['load'] = 0.0  # no load topic to expect: the static load stands in
        return rate_status(expected, counts, elapsed_s, self._values['diagnostics.rate_tolerance'])

    # --- recording ---------------------------------------------------------------
    def _start_recording(self):
        from acbb_ros.bag.writer import BagRecorder, RecordingError
        from acbb_ros.ros.recording import attach_recorder

        directory = self._values['recording.directory']
        if not directory:
            # With the namespace: monitors started together in one host get folders of their own.
            suffix = self.get_namespace().strip('/').replace('/', '_')
            directory = time.strftime('acbb_bag_%Y%m%d_%H%M%S') + (f'_{suffix}' if suffix else '')
        if self._activations:  # the managed node activated again: a bag per activation
            directory = f'{directory}_{self._activations}'
        topics = {}
        known = recorded_types(self._values)
        for topic in self._values['recording.topics']:
            if topic == 'speed' and self._values['speed_joint']:
                topic = JOINT_STATES_TOPIC  # the speed comes from there
            msgtype = known.get(topic)
            if msgtype is None:
                raise ConfigError(
                    'recording.topics',
                    f'cannot record {topic!r} (known: {", ".join(known)})',
                )
            topics[self.resolve_topic_name(topic)] = msgtype
        self._recording_directory = directory
        self._min_free_bytes = self._values['recording.min_free_bytes']
        try:
            self._recorder = BagRecorder(
                directory,
                topics,
                max_bytes=self._values['recording.max_bytes'] or None,
                max_duration_s=self._values['recording.max_duration_s'] or None,
                reserve_bytes=self._values['recording.reserve_bytes'],
                min_free_bytes=self._min_free_bytes,
                resume_on_space=self._values['recording.resume_on_space'],
            )
        except RecordingError as exc:
            raise ConfigError('recording.directory', str(exc)) from exc
        self._recording_subscriptions = attach_recorder(self, self._recorder, list(topics))
        self.get_logger().info(f'recording {len(topics)} topics to {directory}')

    def _deactivate(self):
        """Stop subscribing, publishing and recording (the reverse of :meth:`_activate`)."""
        for timer in (self._timer, self._diagnostics_timer):
            timer.cancel()
            self.destroy_timer(timer)
        for subscription in self._inputs + list(getattr(self, '_recording_subscriptions', [])):
            self.destroy_subscription(subscription)
        self._inputs, self._recording_subscriptions = [], []
        for publisher in [*self._outputs.values(), self._pub_markers, self._pub_diagnostics]:
            self.destroy_publisher(getattr(publisher, 'publisher', publisher))  # unmirrored
        self._outputs = {}
        self._close_foxglove()
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None

    def _serve_foxglove(self):
        """Start the Foxglove WebSocket server; mirror every output to it."""
        from acbb_ros.ros.foxglove_server import FoxgloveServer

        self._foxglove = FoxgloveServer(
            self.get_fully_qualified_name(),
            self._values['foxglove.host'],
            self._values['foxglove.port'],
        )
        clock = self.get_clock()

        def mirror(publisher, topic):
            name = self.resolve_topic_name(topic)
            return self._foxglove.mirror(publisher, name, PUBLISHED_TYPES[topic], clock)

        self._outputs = {t: mirror(p, t) for t, p in self._outputs.items()}
        self._pub_markers = mirror(self._pub_markers, 'markers')
        self._pub_diagnostics = mirror(self._pub_diagnostics, '/diagnostics')
        self.get_logger().info(
            f'Foxglove WebSocket server on ws://{self._values["foxglove.host"]}:'
            f'{self._foxglove.port}'
        )

    def _close_foxglove(self):
        if getattr(self, '_foxglove', None) is not None:
            self._foxglove.close()
            self._foxglove = None

    def close(self):
        """Stop background work and close the recording cleanly."""
        self._close_foxglove()
        self._worker.shutdown(wait=False, cancel_futures=True)
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None


def recording_status(health, directory, min_free_bytes):
    """
    Level, message and values of the ``…: recording`` status from a RecorderHealth.

    OK while recording with room; WARN below ``min_free_bytes`` free or after
    losses; ERROR while paused by a full disk or stopped by a write error,
    with the reason. Values: totals, then ``lost <topic>`` per topic that lost any.
    """
    lost = health.lost_messages
    free = health.free_bytes
    if health.state == 'paused':
        level = ERROR
        message = f'recording paused, disk full: {health.reason}; resumes when space returns'
    elif health.state == 'stopped':
        level = ERROR
        message = f'recording stopped: {health.reason}'
    elif health.low_space:
        level = WARN
        message = (
            f'recording to {directory}: only {free / 2**20:.1f} MiB free '
            f'(warns below {min_free_bytes / 2**20:.1f} MiB)'
        )
    elif lost:
        level = WARN
        message = f'recording to {directory}; {lost} messages lost'
        if health.reason:
            message += f' (last error: {health.reason})'
    else:
        level, message = OK, f'recording to {directory}'
    values = {
        'state': health.state,
        'messages': sum(health.written.values()),
        'lost_messages': lost,
        'lost_bytes': health.lost_bytes,
        'free_bytes': free,
        'failures': health.failures,
        'resumes': health.resumes,
        'segments': health.segments,
        'reason': health.reason,
    }
    for topic, count in health.lost.items():
        if count:
            values[f'lost {topic}'] = count
    return level, message, values


def _named(stamp, frame, names, values):
    msg = JointState()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    return msg


def _key_values(mapping):
    return [KeyValue(key=key, value=text) for key, text in status_texts(mapping)]


def main(argv=None):
    """Entry point of ``bearing_monitor``; returns the exit code."""
    return run_process(sys.argv if argv is None else argv, BearingMonitor, rclpy.spin, close_node)


if __name__ == '__main__':
    sys.exit(main())
