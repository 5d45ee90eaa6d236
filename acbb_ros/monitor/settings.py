"""
Every setting of the monitor, as one schema.

The node declares them as parameters; the replay reads the same names.

:data:`SETTINGS` are what :class:`~acbb_ros.monitor.core.MonitorCore` needs;
:data:`RECORDING` are the node's recorder (read-only once started);
:data:`DIAGNOSTICS` its /diagnostics (hardware id, period, expected input rates).
:func:`check_settings` checks each value against its setting, then the
relations between them; :func:`build_model` turns settings into the model.
"""

import math

from acbb_ros.errors import ConfigError
from acbb_ros.model.bearing import load_bearing
from acbb_ros.model.defect import DROP_LAWS, YAML_KEYS, check_defect_fits, defect_from_mapping
from acbb_ros.model.options import DROP_DIRECTIONS, GYRO_SIGNS, HERTZ_ROUTES, ModelOptions
from acbb_ros.model.solver import BearingModel
from acbb_ros.schema import Schema, Setting

#: The defect's YAML keys; settings carry them as ``defect.<key>``.
DEFECT_KEYS = YAML_KEYS
#: Cycle triggers: solve on a timer, or on each new load message.
CYCLE_TRIGGERS = ('timer', 'load')
#: Fewest vibration samples per diagnosis window: what the diagnosis needs to
#: assess a window at all (it also wants 10 ball passages, checked there).
MIN_WINDOW_SAMPLES = 64

SETTINGS = Schema(
    [
        Setting('bearing', 'b218', 'bundled bearing name or YAML path'),
        Setting('defect_enabled', True, 'model the outer-raceway defect'),
        Setting('defect.center_azimuth_deg', 270.0, 'defect centre azimuth [deg]'),
        Setting('defect.axial_width_mm', 3.0, 'defect axial width a [mm]'),
        Setting('defect.angular_length_deg', 4.0, 'defect angular length theta_b [deg]'),
        Setting('defect.depth_mm', 0.05, 'defect depth H [mm]'),
        Setting('defect.offset_mm', 0.0, 'defect offset L from the track [mm]'),
        Setting('defect.deflection_deg', 0.0, 'defect deflection angle alpha_beta [deg]'),
        Setting(
            'model.gyro_sign',
            1,
            'gyroscopic friction direction: 1 derived, 0 none, -1 opposite',
            -1,
            1,
            choices=GYRO_SIGNS,
        ),
        Setting(
            'model.include_zp', True, 'keep the axial offset zp of the inner groove centre locus'
        ),
        Setting('model.hertz', 'exact', 'Hertz constant route', choices=HERTZ_ROUTES),
        Setting('model.drop_law', 'flat_sagitta', 'defect drop law', choices=DROP_LAWS),
        Setting(
            'model.drop_direction',
            'radial',
            'direction of the defect drop',
            choices=DROP_DIRECTIONS,
        ),
        Setting('rate_hz', 100.0, 'prediction cycle rate [Hz]', 1.0, 2000.0),
        Setting(
            'cycle_trigger',
            'timer',
            "'timer': solve every cycle; 'load': solve on each new load message",
            choices=CYCLE_TRIGGERS,
            dynamic=False,
        ),
        Setting('input_timeout_s', 0.5, 'inputs older than this are stale [s]', 0.01, 60.0),
        # 10 loads (0.1 s at 100 Hz): one glitched stamp is rejected, ten in a row that
        # agree on a new stamp-to-receipt offset are a lasting clock step (NTP, a restart).
        Setting(
            'load_stamp_confirm',
            10,
            "cycle_trigger 'load': loads in a row that confirm a stamp step as the new time base",
            1,
            100000,
        ),
        Setting('frame_id', 'bearing', 'frame the load must be expressed in', allow_empty=False),
        Setting(
            'accept_empty_frame_id',
            True,
            'take a load with an empty header.frame_id as expressed in frame_id '
            '(counted, warned once); false: reject it',
        ),
        Setting(
            'static_load.enabled',
            False,
            'no load topic: use the static load below in every cycle (needs cycle_trigger timer)',
        ),
        Setting(
            'static_load.force_x_n', 0.0, 'static load: radial force Fx on the inner ring [N]'
        ),
        Setting(
            'static_load.force_y_n', 0.0, 'static load: radial force Fy on the inner ring [N]'
        ),
        Setting('static_load.force_z_n', 0.0, 'static load: thrust Fz on the inner ring [N]'),
        Setting('static_load.moment_x_nm', 0.0, 'static load: moment Mx on the inner ring [N m]'),
        Setting('static_load.moment_y_nm', 0.0, 'static load: moment My on the inner ring [N m]'),
        Setting(
            'speed_joint',
            '',
            'read the shaft speed from this joint\'s velocity in a sensor_msgs/JointState '
            '(topic joint_states) instead of std_msgs/Float64 speed; empty: Float64',
            dynamic=False,
        ),
        Setting(
            'vibration_sample_rate_hz',
            20000.0,
            'sample rate of the vibration blocks [Hz]',
            100.0,
            1e6,
        ),
        Setting('max_speed_rpm', 20000.0, 'speeds above this are rejected [rpm]', 1.0, 1e6),
        Setting('max_force_n', 1e6, 'force components above this are rejected [N]', 1.0, 1e9),
        Setting(
            'max_moment_nm', 1e4, 'moment components above this are rejected [N m]', 1e-3, 1e7
        ),
        Setting(
            'signature.speed_tolerance',
            0.02,
            'relative speed change that triggers a new signature',
            0.0,
            1.0,
        ),
        Setting(
            'signature.load_tolerance',
            0.05,
            'relative load change that triggers a new signature',
            0.0,
            1.0,
        ),
        Setting('diagnosis.enabled', True, 'compare the measured vibration with the prediction'),
        Setting(
            'diagnosis.window_s', 1.0, 'length of the vibration window diagnosed [s]', 0.1, 60.0
        ),
        Setting('diagnosis.period_s', 1.0, 'how often the window is diagnosed [s]', 0.05, 600.0),
        Setting(
            'diagnosis.line_frequency_hz',
            0.0,
            'mains frequency whose multiples explain envelope lines (0: off) [Hz]',
            0.0,
            1000.0,
        ),
        # Sensor health (ISO 13373-1: check the measurement chain before analysing its
        # data). A block failing one of these is kept out of the diagnosis, `inputs`
        # warns naming the fault and `fault` is "not assessed" until the window is clean.
        Setting(
            'vibration.checks_enabled',
            True,
            'check each vibration block for sensor faults (flat, clipped, stuck, RMS, gaps)',
        ),
        # Below any DAQ's quantisation step (a 24-bit ADC over +-50 g: 6e-5 m/s^2):
        # a block this flat is one repeated number.
        Setting(
            'vibration.flat_ptp_mps2',
            1e-6,
            'a block with a smaller peak-to-peak is a flat line [m/s^2]',
            0.0,
            1e3,
        ),
        # 5 ms is 100 samples at 20 kHz: broadband bearing vibration plus sensor noise
        # changes the ADC code every few samples; holding one value for 5 ms is a
        # frozen channel (typical DAQ "stuck sample" checks use 50-200 samples).
        Setting(
            'vibration.stuck_s',
            0.005,
            'one value repeated this long is a stuck sensor [s]',
            1e-4,
            10.0,
        ),
        # A saturated amplifier or ADC leaves plateaus at the rail. A full-scale sine
        # on a 16-bit ADC has 0.5 % of its samples at the top code, broadband
        # vibration far fewer; 1 % at the block's peak is clipping.
        Setting(
            'vibration.clip_fraction',
            0.01,
            'share of samples at the peak magnitude that means clipping [-]',
            1e-4,
            1.0,
        ),
        # 1e-3 m/s^2 (0.1 mg) RMS is below the broadband noise floor of industrial
        # ICP accelerometers (typically 0.2-1 mg), so a live sensor never reads less.
        Setting(
            'vibration.min_rms_mps2',
            1e-3,
            'AC RMS of a block below this is implausible (no live sensor) [m/s^2]',
            0.0,
            1e3,
        ),
        # 1000 m/s^2 (about 100 g) RMS: machinery accelerometers span +-50-500 g peak,
        # and ISO 10816 severity zones end far below this on bearing housings.
        Setting(
            'vibration.max_rms_mps2',
            1000.0,
            'AC RMS of a block above this is implausible (overload, wrong scale) [m/s^2]',
            1e-3,
            1e6,
        ),
        # Receipt-time jitter of blocks over the 5-10 s span measured is a few %; a 10 %
        # shortfall is samples dropped by the DAQ, the network or the publisher.
        Setting(
            'vibration.missing_fraction',
            0.1,
            'share of the samples vibration_sample_rate_hz implies that may be missing [-]',
            0.001,
            1.0,
        ),
        # Blocks come every 10-100 ms; 1 s without one is a lost sensor stream.
        Setting(
            'vibration.timeout_s',
            1.0,
            'after this long without a vibration block the fault is not assessed [s]',
            0.01,
            600.0,
        ),
    ]
)
DEFAULTS = SETTINGS.defaults

#: Topics the node records by default (relative names resolve in its namespace).
DEFAULT_RECORDED_TOPICS = [
    'speed',
    'load',
    'vibration',
    'ball_states',
    'stiffness',
    'displacement',
    'signature',
    'fault',
    '/diagnostics',
]
RECORDING = Schema(
    [
        Setting(
            'recording.enabled',
            False,
            'record inputs and outputs to an MCAP rosbag2 directory',
            dynamic=False,
        ),
        Setting(
            'recording.directory',
            '',
            'bag directory (empty: ./acbb_bag_<time>[_<namespace>])',
            dynamic=False,
        ),
        Setting(
            'recording.topics',
            DEFAULT_RECORDED_TOPICS,
            'topics to record (relative names resolve in the namespace)',
            dynamic=False,
        ),
        Setting(
            'recording.max_bytes',
            0,
            'start a new bag segment after this many bytes (0: never)',
            0,
            2**62,
            dynamic=False,
        ),
        Setting(
            'recording.max_duration_s',
            0.0,
            'start a new segment after this long (0: never) [s]',
            0.0,
            1e7,
            dynamic=False,
        ),
        # 100 MiB: the default topics write about 0.2 MB/s (20 kHz vibration as
        # float64 dominates), so this warns about 8 minutes before the disk is full.
        Setting(
            'recording.min_free_bytes',
            100 * 2**20,
            "'recording' warns when the disk has less free space than this (0: never) [bytes]",
            0,
            2**62,
            dynamic=False,
        ),
        Setting(
            'recording.resume_on_space',
            True,
            'after a full disk, go on recording in a new segment once space returns',
            dynamic=False,
        ),
        # 256 KiB: four 64 KiB chunks, what finishing a segment of the default
        # chunking needs (the recorder grows it with the segment's summary).
        Setting(
            'recording.reserve_bytes',
            256 * 2**10,
            'space held back to finish the segment and metadata.yaml on a full disk [bytes]',
            0,
            2**40,
            dynamic=False,
        ),
    ]
)
#: The node's /diagnostics: what it names, how often, and the input rates it expects.
DIAGNOSTICS = Schema(
    [
        Setting(
            'hardware_id',
            '',
            'the asset monitored, as hardware_id of every status, e.g. "spindle 3 front" '
            '(empty: the node namespace)',
            dynamic=False,
        ),
        Setting(
            'diagnostics.period_s',
            1.0,
            'how often /diagnostics is published [s] (aggregators expect about 1 s)',
            0.05,
            60.0,
            dynamic=False,
        ),
        Setting(
            'diagnostics.expected_rate.speed_hz',
            100.0,
            'expected rate of speed messages (0: not checked) [Hz]',
            0.0,
            1e5,
        ),
        Setting(
            'diagnostics.expected_rate.load_hz',
            100.0,
            'expected rate of load messages (0: not checked) [Hz]',
            0.0,
            1e5,
        ),
        Setting(
            'diagnostics.expected_rate.vibration_hz',
            20.0,
            'expected rate of vibration blocks (0: not checked) [Hz]',
            0.0,
            1e5,
        ),
        Setting(
            'diagnostics.rate_tolerance',
            0.2,
            'relative difference of a measured input rate from the expected one that WARNs',
            0.0,
            10.0,
        ),
    ]
)
#: The optional Foxglove WebSocket server (``pip install ".[foxglove]"``).
FOXGLOVE = Schema(
    [
        Setting(
            'foxglove.enabled',
            False,
            'serve the outputs to Foxglove over WebSocket (foxglove-sdk)',
            dynamic=False,
        ),
        Setting(
            'foxglove.host',
            '127.0.0.1',
            'address the server listens on (0.0.0.0: every interface)',
            dynamic=False,
            allow_empty=False,
        ),
        Setting(
            'foxglove.port',
            8765,
            "server port (Foxglove's default 8765; 0: any free port)",
            0,
            65535,
            dynamic=False,
        ),
    ]
)
#: Vibration message types the node can subscribe to (the replay reads either from a bag).
VIBRATION_TYPES = {
    'float64': 'std_msgs/msg/Float64MultiArray',
    'float32': 'std_msgs/msg/Float32MultiArray',
}
#: The node's input message types (fixed at start-up: a subscription has one type).
NODE_INPUTS = Schema(
    [
        Setting(
            'vibration_type',
            'float64',
            'vibration message type: float64 (std_msgs/Float64MultiArray) or float32 '
            '(std_msgs/Float32MultiArray)',
            choices=tuple(VIBRATION_TYPES),
            dynamic=False,
        ),
    ]
)
#: Everything the live node declares.
NODE_SETTINGS = SETTINGS + RECORDING + DIAGNOSTICS + FOXGLOVE + NODE_INPUTS


def check_settings(values):
    """
    Return a full settings dict: defaults, then ``values``, each checked; then the relations.

    The node's parameters arrive typed by rclpy, but the replay's come from YAML
    and the command line, so every value goes through its setting's check here,
    once, for both.
    """
    values = SETTINGS.validate(values)
    if values['static_load.enabled'] and values['cycle_trigger'] == 'load':
        raise ConfigError(
            'cycle_trigger',
            "'load' solves on each load message, and static_load.enabled means there are "
            "none: use cycle_trigger 'timer' with a static load",
        )
    window = values['diagnosis.window_s'] * values['vibration_sample_rate_hz']
    if values['diagnosis.enabled'] and window < MIN_WINDOW_SAMPLES:
        raise ConfigError(
            'diagnosis.window_s',
            f'{values["diagnosis.window_s"]} s at '
            f'{values["vibration_sample_rate_hz"]} Hz is {window:.0f} samples; the envelope '
            f'analysis needs at least {MIN_WINDOW_SAMPLES}',
        )
    return values


def build_model(values):
    """Build the BearingModel of ``values``; a ConfigError names the setting at fault."""
    try:
        bearing = load_bearing(values['bearing'])
    except ConfigError as exc:
        raise ConfigError('bearing', str(exc)) from exc
    defect = None
    if values['defect_enabled']:
        try:
            defect = defect_from_mapping({k: values[f'defect.{k}'] for k in DEFECT_KEYS})
            check_defect_fits(defect, bearing)  # the default (fig14) spall is b218's
        except ConfigError as exc:
            raise ConfigError(f'defect.{exc.key}', str(exc).split(': ', 1)[-1]) from exc
    try:
        options = ModelOptions(
            **{k.split('.', 1)[1]: values[k] for k in values if k.startswith('model.')}
        )
    except ConfigError as exc:
        raise ConfigError(f'model.{exc.key}', str(exc).split(': ', 1)[-1]) from exc
    return BearingModel(bearing, defect, options)


#: The static load's settings, in Load order (Fx, Fy, Fz, Mx, My).
STATIC_LOAD_KEYS = tuple(
    f'static_load.{k}'
    for k in ('force_x_n', 'force_y_n', 'force_z_n', 'moment_x_nm', 'moment_y_nm')
)


def static_load_settings(text):
    """
    Return the settings of ``--static-load FX,FY,FZ[,MX,MY]`` (N, N m).

    Raises
    ------
    ConfigError
        Not 3 or 5 finite numbers (naming ``--static-load``).

    """
    parts = [p.strip() for p in str(text).split(',')]
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        numbers = None
    if numbers is None or len(numbers) not in (3, 5) or not all(map(math.isfinite, numbers)):
        raise ConfigError(
            '--static-load',
            f'expected FX,FY,FZ or FX,FY,FZ,MX,MY in N and N m, got {text!r}',
        )
    numbers += [0.0] * (5 - len(numbers))
    return {'static_load.enabled': True, **dict(zip(STATIC_LOAD_KEYS, numbers, strict=True))}


def defect_settings(defect_mapping):
    """Return the settings entries of a defect given in YAML form (``config/defects/*.yaml``)."""
    return {f'defect.{k}': float(v) for k, v in defect_mapping.items()}
