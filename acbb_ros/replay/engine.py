"""
``acbb replay``: the bearing monitor over recorded bags, offline, as fast as the CPU allows.

The live node (:mod:`acbb_ros.ros.monitor_node`) is a thin ROS layer over
:class:`acbb_ros.monitor.MonitorCore`; this module drives the same core from
a rosbag2 bag instead of DDS:

* **Input.** A rosbag2 bag (MCAP or sqlite3 storage; a folder with
  ``metadata.yaml``, or a bare ``.mcap`` / ``.db3`` file) read with rosbags'
  ``AnyReader``. The input topics are ``speed``, ``load`` and ``vibration``
  (vibration optional) in the bag's root namespace or in the one namespace
  that holds them (detected; :func:`find_inputs`). A damaged MCAP bag is
  copied into a temporary clean bag first and replayed from there, and the
  result says what was wrong (:class:`acbb_ros.bag.reader.BagSource`, through
  the one recovery route :func:`acbb_ros.bag.salvage.salvage`: every record
  before a cut, every intact chunk of a closed file).
* **Clock.** Bag time. Messages are fed in log-time order, each with its log
  time as the receipt time. In ``cycle_trigger: load`` (the replay default)
  every accepted load is solved at its header stamp, exactly as the live node
  does in that mode, so the predictions of a replay equal those of a live run
  on the same inputs (to solver tolerance: the warm start may differ). In
  ``timer`` mode a cycle runs every ``1 / rate_hz`` of bag time. The
  signature and diagnosis jobs, which the node runs in a worker thread, run
  inline right after the cycle that makes them due.
* **Batches.** A cycle's inputs (load, speed, cage angle) do not depend on
  earlier solutions, so the replay begins cycles as their messages come
  (:meth:`~acbb_ros.monitor.MonitorCore.begin_cycle`), solves up to
  :data:`BATCH_STEPS` of them in one ``model.solve_batch`` and finishes them
  in order. A batch ends early wherever something depends on the solutions:
  before a signature or diagnosis job would run, before diagnostics are
  written, before a cycle that cannot be solved, and at the end. Output
  messages are buffered so that the output bag holds everything in the
  order an unbatched replay writes it; ``--no-batch`` solves each cycle on
  its own (``MonitorCore.cycle``, as live). The two agree to solver
  tolerance (each batch warm-starts from the solution before it).
* **Output** (one folder per bag): ``bag/``, a rosbag2 MCAP bag with the
  inputs and every prediction, signature, fault and diagnostics message on
  the topics and types the live node uses, in the inputs' namespace
  (:data:`OUTPUT_TYPES`; outputs stamped with their cycle time); a report
  (``summary.md``, ``summary.json``, ``inputs.png``, ``sweep.png``,
  ``envelope.png``).
* ``--publish`` plays the input topics into a live ROS graph instead
  (rclpy, real time x ``--rate``): the only part that imports rclpy.

:func:`synthesize_rig_bag` writes input bags from the simulated rig's signal
code (no ROS, deterministic): ``tools/make-sample-bags``, the tests and the
benchmark use it.

Stamps and log times are integer nanoseconds, SI inside, rpm only in the
report's text and plots.
"""

from __future__ import annotations

import bisect
import contextlib
import dataclasses
import gc
import itertools
import math
import operator
import re
import shutil
import threading
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from acbb_ros.errors import ConfigError
from acbb_ros.monitor.core import FAULT_LEVELS, MonitorCore, status_texts
from acbb_ros.monitor.inputs import sensor_problems
from acbb_ros.monitor.settings import DEFAULTS, check_settings
from acbb_ros.bag.cdr import (
    JointStateEncoder,
    decode_float64,
    decode_float64_multi_array,
    decode_wrench_stamped,
    serialize_diagnostics,
)
from acbb_ros.bag.fast_read import message_batches
from acbb_ros.bag.reader import BagSource, offered_qos_of
from acbb_ros.bag.writer import OFFLINE_CHUNK_SIZE, OFFLINE_ZSTD_LEVEL
from acbb_ros.errors import ReplayError
from acbb_ros.monitor.contract import (
    DIAGNOSTICS_PERIOD_NS,
    JOINT_STATES_TOPIC,
    NODE_NAME,
    OUTPUT_QOS,
    OUTPUT_TYPES,
    REQUIRED_ROLES,
)
from acbb_ros.replay.report import write_report
from acbb_ros.replay.settings import DEFAULT_TRIGGER
from acbb_ros.replay.rates import RATE_TOLERANCE, MeasuredRate, measure_vibration_rate
from acbb_ros.replay.topics import find_inputs
from acbb_ros.bag.writer import BagRecorder, TopicSpec, offered_qos

EXIT_OK, EXIT_FAILED = 0, 1
#: A replay in which more than this share of an input's messages was rejected,
#: or of the solved cycles failed, is not a result: it says so and fails.
TROUBLE_SHARE = 0.5
_NUMBER = re.compile(r'[-+]?\d+(\.\d*)?([eE][-+]?\d+)?')
#: costs ~0.5-1 ms, nearly all of it Python overhead of the ~100 numpy calls
#: per Newton iteration; batched, that overhead is shared, and past ~100
#: steps a step costs ~0.05 ms. In practice batches end earlier, before the
#: next diagnosis (once per diagnosis.period_s, 1 s) or signature; the cap
#: only bounds the memory of long stretches without either (~20 kB a step).
BATCH_STEPS = 256
#: Inputs copied to the output bag while no cycle is pending are handed to the output queue
#: once this many wait (checked after each batch of messages read: memory stays bounded in a
#: bag without cycles); any other output written first takes them along, in order.
INPUT_RUN = 256
#: Records for the output bag are queued and handed to BagRecorder.write_many in runs of at
#: least this many (~15 s of a rig replay's output, ~9 chunks of 1 MiB): each call costs
#: ~0.2-0.3 ms of numpy book-keeping besides its messages, and the cycles' flushes alone
#: would give one run per ~80 messages. Measured on the 60 s rig bag (write stage, CPU):
#: 1024 (one chunk) ~0.099 s, 4096 ~0.09, 8192 ~0.087, 16384 no better. The file is the
#: same as that of one write each (write_many's contract); the queue holds ~10 MB at most.
OUTPUT_RUN = 8192
#: JointState rows up to this long are handed to the output bag as bytes copies (a void array's
#: tolist: one C loop), longer ones as memoryviews of their block (a Python slice each, ~90 ns,
#: no copy, but tracked by the garbage collector). Measured per row: 636 bytes (stiffness)
#: 45 ns as bytes, 132 bytes 16 ns; 3308 bytes (ball_states) 530 ns as bytes.
SMALL_ROW_BYTES = 1024
#: The stages of ReplayResult.timing, which add up to its elapsed_s: reading and decoding the
#: inputs; solving the cycles and finishing them in the core; the signature and diagnosis
#: jobs; encoding and writing the output bag; the sensor checks of the vibration blocks;
#: 'feed': the rest of the message loop (the core's input checks and the beginning of each
#: cycle, the replay's per-message and per-cycle book-keeping, the diagnostics messages'
#: statuses); 'other': the rest of the
#: replay (opening the bag, measuring the vibration rate, the output folder, opening and
#: closing the output bag, the result).
TIMING_STAGES = ('read', 'cycle', 'signature', 'diagnosis', 'write', 'checks', 'feed', 'other')
#: Progress is reported every this many messages (cheap: one division).
PROGRESS_EVERY = 256
#: Rejection reasons kept as examples for the report (the counts are complete).
MAX_REJECTION_EXAMPLES = 5
#: Young-generation threshold of the garbage collector while a bag is replayed (default 700):
#: one young collection for a 60 s bag instead of ~45, and full ones 100 times rarer; at most
#: this many container objects wait for a collection (a few MB).
REPLAY_GC_THRESHOLD = 10_000


# --------------------------------------------------------------------------
# The replay of one bag


@dataclasses.dataclass(frozen=True)
class ReplayResult:
    """What the replay of one bag did (plain data: it crosses process boundaries)."""

    bag: str
    name: str
    out_dir: str = ''
    output_bag: str = ''
    error: str = ''  #: why the bag could not be replayed at all ('' if it was)
    damage: str = ''  #: what is wrong with a bag that was replayed in part
    storage: str = ''
    namespace: str = ''
    topics: dict = dataclasses.field(default_factory=dict)  #: role -> topic
    start_ns: int = 0
    duration_s: float = 0.0  #: log-time span of the inputs replayed [s]
    elapsed_s: float = 0.0  #: wall time of the replay, report excluded [s]
    messages: dict = dataclasses.field(default_factory=dict)  #: role -> messages replayed
    ignored_messages: int = 0  #: messages of other topics (e.g. recorded outputs) not replayed
    cycles: int = 0
    predictions: int = 0
    failures: int = 0
    rejected: dict = dataclasses.field(default_factory=dict)  #: role -> rejected messages
    rejection_examples: tuple = ()
    signatures: int = 0
    diagnoses: tuple = ()  #: per diagnosed window: dict (see _diagnosis_row)
    job_failures: dict = dataclasses.field(default_factory=dict)  #: kind -> [count, first message]
    verdict: dict = None
    #: stage -> wall time [s], the stages of TIMING_STAGES: together elapsed_s
    timing: dict = dataclasses.field(default_factory=dict)
    batches: int = 0  #: batched solves of the solvable cycles (0: each solved on its own)
    settings: dict = dataclasses.field(default_factory=dict)
    files: tuple = ()
    notices: tuple = ()  #: one-time warnings (empty frame_id taken, rate mismatch, ...)
    #: Where the vibration sample rate came from: 'given', 'from the bag', 'default' ('': none).
    vibration_rate_source: str = ''
    #: Why the replay gave (nearly) nothing: most inputs rejected, most cycles failed ('': fine).
    trouble: str = ''
    #: Vibration blocks with a sensor fault (flat line, clipping, ...) and the first one's
    #: reason ('' if none): the windows holding them were not assessed.
    sensor_fault_blocks: int = 0
    sensor_fault: str = ''

    @property
    def speedup(self):
        """Bag time replayed per wall second [-]."""
        return self.duration_s / self.elapsed_s if self.elapsed_s > 0 else math.nan

    @property
    def ok(self):
        return not self.error and not self.damage and not self.trouble


def _diagnosis_row(t_s, d):
    def deg(x):
        return None if x is None else math.degrees(x)

    return {
        'time_s': t_s,
        'level': d.level,
        'assessed': bool(d.assessed),
        'indicator': float(d.indicator),
        'predicted_frequency_hz': d.predicted_frequency,
        'matched_frequency_hz': d.matched_frequency,
        'frequency_error': d.frequency_error,
        'harmonics_found': int(d.harmonics_found),
        'harmonics': len(d.harmonic_ratios),
        'size_estimate_deg': deg(d.size_estimate),
        'size_uncertainty_deg': deg(d.size_uncertainty),
        'fault_type': d.fault_type,
        'hypothesis': d.hypothesis,
        'threshold': float(d.threshold),
        **{f'indicator_{name}': value for name, value in d.indicators().items()},
        'dominance': d.dominance,
        'frequency_source': d.frequency_source,
        'message': d.message,
    }


def verdict_of(rows):
    """
    One verdict over the diagnosed windows: the level most of them have.

    A tie goes to the worse level. At level 'fault' the fault type is the
    one most 'fault' windows have. The details (fault type, indicators,
    frequencies, size) are those of the latest window at that level (and
    type). None without an assessed window.
    """
    assessed = [r for r in rows if r['assessed']]
    if not assessed:
        return None
    counts = {level: sum(r['level'] == level for r in assessed) for level in FAULT_LEVELS}
    level = max(FAULT_LEVELS, key=lambda lv: (counts[lv], FAULT_LEVELS[lv]))
    at_level = [r for r in assessed if r['level'] == level]
    # Fault types among the 'fault' windows; the verdict's is the most common one (a tie
    # goes to the latest), and its details are those of the latest window of that type.
    type_counts = {}
    for r in assessed:
        if r['level'] == 'fault':
            type_counts[r['fault_type']] = type_counts.get(r['fault_type'], 0) + 1
    if level == 'fault':
        kind = max(
            type_counts,
            key=lambda t: (
                type_counts[t],
                max(i for i, r in enumerate(at_level) if r['fault_type'] == t),
            ),
        )
        at_level = [r for r in at_level if r['fault_type'] == kind]
    latest = at_level[-1]
    return dict(
        latest,
        counts=counts,
        fault_type_counts=type_counts,
        windows=len(assessed),
        max_indicator=max(r['indicator'] for r in assessed),
    )


@dataclasses.dataclass(frozen=True)
class _DeferredDiagnostics:
    """A diagnostics message due while cycles were pending.

    It keeps what the message reports that they cannot change.
    """

    time_ns: int
    inputs: object  #: MonitorCore.status_inputs at time_ns
    messages: int  #: input messages replayed by then


class _Replayer:
    """The per-bag state of a replay: the core, the output bag, the counters, the report data."""

    def __init__(
        self, source, inputs, settings, out_dir, batch_steps=BATCH_STEPS, core=None, history=True
    ):
        self.source, self.inputs, self.settings = source, inputs, settings
        self.source_start = source.reader.start_time
        self.core = MonitorCore(settings) if core is None else core
        self.trigger = settings['cycle_trigger']
        # The trigger as flags (feed tests them every message).
        self._timer, self._on_stamps = self.trigger == 'timer', self.trigger == 'load'
        self.frame = settings['frame_id']
        ns = inputs.namespace
        self.fqn = f'{ns}/{NODE_NAME}'
        self.out_topics = {
            name: name if name.startswith('/') else f'{ns}/{name}' for name in OUTPUT_TYPES
        }
        # QoS: the inputs' as the input bag has it, the outputs' as the live node offers.
        specs = {
            topic: TopicSpec.from_type(
                topic, inputs.types[role], offered_qos_of(source.reader, topic)
            )
            for role, topic in inputs.topics.items()
        }
        specs.update(
            {
                self.out_topics[name]: TopicSpec.from_type(
                    self.out_topics[name], msgtype, [offered_qos(*OUTPUT_QOS[name][:2])]
                )
                for name, msgtype in OUTPUT_TYPES.items()
            }
        )
        self.bag_dir = Path(out_dir) / 'bag'
        self.recorder = BagRecorder(
            self.bag_dir,
            specs,
            chunk_size=OFFLINE_CHUNK_SIZE,
            zstd_level=OFFLINE_ZSTD_LEVEL,
            chunk_crc=False,  # zstd's frame checksums instead: the same check, ~10x cheaper
            durable=False,  # offline: a crash means replaying again, no fsync needed
            flush_interval_s=None,
            background_flush=False,
        )
        self._encoders = {}
        self.messages = {role: 0 for role in inputs.topics}
        self.rejection_examples = []
        self.notices = []
        # (role, reason with its numbers blanked) -> [count, the first reason as given]
        self.reasons = {}
        self.signatures = 0
        self.diagnoses = []
        self.latest_diagnosis = {}  # level -> Diagnosis (the report's envelope spectrum)
        self.job_failures = {}
        # Wall time of the replay by stage [s] (see ReplayResult.timing).
        self.timing = dict.fromkeys(TIMING_STAGES, 0.0)
        self.cycle_time_s = math.nan
        # For the report: ([t_ns], [speed [rad/s]]) of the accepted speeds; ([t_ns], [Fx Fy Fz
        # [N] Mx My Mz [N m], ...]) of every load, the wrenches as decoded one after the other
        # (the report takes the five it plots). Flat lists of numbers: no object a message
        # that lives as long as the replay (such tuples, 12000 on the 60 s rig bag, drove 3 of
        # its 7 young collections of the garbage collector). Kept only with ``history`` (a
        # replay without its report leaves them empty: nothing reads them).
        self.history = {'speed': ([], []), 'load': ([], [])}
        self._history = bool(history)
        if self._history:
            self._speed_ns, self._speeds = (x.append for x in self.history['speed'])
            self._load_ns = self.history['load'][0].append
            self._wrenches = self.history['load'][1].extend
        self.next_diagnostics_ns = None
        self.last_log_ns = None
        self.next_cycle_ns = None
        # The first log time [ns] at which feed has a timer cycle or a diagnostics message to
        # write first (-inf: the first message sets the clocks): one comparison a message.
        self._next_event_ns = -math.inf
        # Each role's part of feed: (self, msg, log_ns) -> None or why the message was
        # rejected (the functions, not bound methods: no reference cycle through self).
        self._takers = {
            'speed': _Replayer._take_speed,
            'load': _Replayer._take_load,
            'vibration': _Replayer._take_vibration,
        }
        self.period_ns = int(round(1e9 / settings['rate_hz']))
        self.batch_steps = int(batch_steps)  # 0: every cycle solved on its own
        # Cycles begun and not yet solved: (PendingCycle, log time [ns], jobs due after it).
        self._pending = []
        # What is to be written, in order, once the pending cycles are solved (or, while none
        # is, the inputs copied since the last output, written as one run before any other):
        # (topic, data, log_ns) of an input, (None, _DeferredDiagnostics, log_ns) of a
        # diagnostics message. Each pending cycle's records go before the entry at its slot.
        self._writes = []
        self._slots = []  # per pending cycle: len(self._writes) when it began
        self._deferred = []  # indices in self._writes of the diagnostics messages
        self.batches = 0
        # Records for the output bag, in order, not yet handed to the recorder (see OUTPUT_RUN).
        self._out_topics, self._out_datas, self._out_log_times = [], [], []

    # --- output ---------------------------------------------------------------
    def write_input(self, topic, data, log_ns):
        """Copy an input message to the output bag.

        It goes after the records of any cycle still pending. (The message loop
        appends to ``_writes`` itself and calls :meth:`inputs_written` per batch.)
        """
        self._writes.append((topic, data, log_ns))
        self.inputs_written()

    def inputs_written(self):
        """Hand a long run of copied inputs on while no cycle is pending (bounded memory)."""
        if not self._pending and len(self._writes) >= INPUT_RUN:
            self._write_inputs()

    def _write_inputs(self):
        """Write the inputs copied while no cycle was pending: they go before anything later."""
        if self._writes:
            topics, datas, log_times = zip(*self._writes, strict=True)
            self._writes = []
            self._queue(topics, datas, log_times)

    def _queue(self, topics, datas, log_times):
        """Queue records for the output bag; hand the queue to the recorder once it is long."""
        self._out_topics += topics
        self._out_datas += datas
        self._out_log_times += log_times
        if len(self._out_datas) >= OUTPUT_RUN:
            self.drain()

    def drain(self):
        """Write the queued records to the output bag (one BagRecorder.write_many)."""
        if self._out_datas:
            started = time.perf_counter()
            columns = self._out_topics, self._out_datas, self._out_log_times
            self._out_topics, self._out_datas, self._out_log_times = [], [], []
            self.recorder.write_many(*columns)
            self.timing['write'] += time.perf_counter() - started

    def _encoder(self, topic, names):
        key = (topic, tuple(names))
        encoder = self._encoders.get(key)
        if encoder is None:
            encoder = self._encoders[key] = JointStateEncoder(self.frame, names)
        return encoder

    def _write_named(self, topic, stamp_ns, log_ns, names, values):
        self._write_inputs()
        encoder = self._encoder(topic, names)
        self._queue((self.out_topics[topic],), (encoder.encode(stamp_ns, values),), (log_ns,))

    def _diagnostics(self, now_ns):
        """Write the diagnostics message at ``now_ns``.

        It is written now, or after the pending cycles are finished.
        """
        if self._pending:
            self._deferred.append(len(self._writes))
            self._writes.append(
                (
                    None,
                    _DeferredDiagnostics(
                        now_ns, self.core.status_inputs(now_ns), sum(self.messages.values())
                    ),
                    now_ns,
                )
            )
        else:
            self._write_diagnostics(now_ns)

    def _write_diagnostics(self, now_ns, inputs=None, messages=None):
        self._write_inputs()
        topic, data, log_ns = self._diagnostics_record(now_ns, inputs, messages)
        self._queue((topic,), (data,), (log_ns,))

    def _diagnostics_record(self, now_ns, inputs=None, messages=None):
        """(topic, CDR bytes, log time) of the diagnostics message at ``now_ns``."""
        hardware = self.core.model.bearing.name
        rows = [
            (st.level, f'{self.fqn}: {st.suffix}', st.message, hardware, status_texts(st.values))
            for st in self.core.statuses(now_ns, self.cycle_time_s, inputs)
        ]
        rows.append(
            (
                0,
                f'{self.fqn}: replay',
                f'replaying {self.source.path.name}',
                hardware,
                status_texts(
                    {
                        'messages': sum(self.messages.values()) if messages is None else messages,
                        'source': str(self.source.path),
                    }
                ),
            )
        )
        return self.out_topics['/diagnostics'], serialize_diagnostics(now_ns, rows), now_ns

    # --- the loop --------------------------------------------------------------
    def feed(self, role, msg, log_ns):
        """One input message at its log time [ns].

        ``msg`` is what :func:`_input_decoder` gives for the role: the speed
        [rad/s]; (frame_id, force, moment, stamp [ns]) of a load; (samples,
        first dimension's size or None) of a vibration block.
        """
        if log_ns >= self._next_event_ns:
            self._events(log_ns)
        self.last_log_ns = log_ns
        self.messages[role] += 1
        problem = self._takers[role](self, msg, log_ns)
        if problem:
            self._count_reason(role, problem)
            if len(self.rejection_examples) < MAX_REJECTION_EXAMPLES:
                self.rejection_examples.append(
                    f'{role} at {(log_ns - self.source_start) * 1e-9:.3f} s: {problem}'
                )
        if self.core.notices:
            self.notices.extend(self.core.take_notices())

    def _events(self, log_ns):
        """Run the timer cycles and write the diagnostics due before a message at ``log_ns``."""
        if self._timer:
            if self.next_cycle_ns is None:
                self.next_cycle_ns = log_ns + self.period_ns
            while self.next_cycle_ns < log_ns:  # messages logged at a cycle's time came first
                self._cycle(self.next_cycle_ns, self.next_cycle_ns)
                self.next_cycle_ns += self.period_ns
        if self.next_diagnostics_ns is None:
            self.next_diagnostics_ns = log_ns + DIAGNOSTICS_PERIOD_NS
        elif log_ns >= self.next_diagnostics_ns:
            self._diagnostics(log_ns)
            while self.next_diagnostics_ns <= log_ns:
                self.next_diagnostics_ns += DIAGNOSTICS_PERIOD_NS
        # Integer log times: a timer cycle is due once log_ns > next_cycle_ns.
        cycle_ns = self.next_cycle_ns + 1 if self._timer else math.inf
        self._next_event_ns = min(self.next_diagnostics_ns, cycle_ns)

    def _take_speed(self, msg, log_ns):
        core = self.core
        if isinstance(msg, tuple):  # (names, velocities) of a JointState: the speed_joint's
            problem = core.on_joint_state(msg[0], msg[1], log_ns)
        else:
            problem = core.on_speed(msg, log_ns)
        if problem is None and self._history:
            speed = core.speed
            if speed is not None and speed[1] == log_ns:
                self._speed_ns(log_ns)
                self._speeds(speed[0])
        return problem

    def _take_load(self, msg, log_ns):
        frame_id, force, moment, stamp_ns = msg
        if self._history:
            self._load_ns(log_ns)
            self._wrenches(force)  # Fx Fy Fz
            self._wrenches(moment)  # Mx My Mz
        if not self._on_stamps:
            return self.core.on_load(frame_id, force, moment, log_ns)
        problem = self.core.on_load(frame_id, force, moment, log_ns, stamp_ns)
        if problem is None:
            self._cycle(stamp_ns, log_ns)
        return problem

    def _take_vibration(self, msg, log_ns):
        # (samples, size) or (samples, size, checked): see _check_blocks
        if len(msg) == 2:
            return self.core.on_vibration(msg[0], msg[1], log_ns)
        return self.core.on_vibration(msg[0], msg[1], log_ns, msg[2])

    def _count_reason(self, role, text):
        entry = self.reasons.setdefault((role, _NUMBER.sub('#', text)), [0, text])
        entry[0] += 1

    def top_reason(self, role):
        """Return the most frequent reason of ``role`` ('solver' for failed cycles), or ''."""
        entries = [v for (r, _), v in self.reasons.items() if r == role]
        return max(entries, key=lambda e: e[0])[1] if entries else ''

    def finish(self):
        """Cycles still due in timer mode and the final diagnostics, at the last message's time."""
        if self.last_log_ns is None:
            return
        if self.trigger == 'timer' and self.next_cycle_ns is not None:
            while self.next_cycle_ns <= self.last_log_ns:
                self._cycle(self.next_cycle_ns, self.next_cycle_ns)
                self.next_cycle_ns += self.period_ns
        self._diagnostics(self.last_log_ns)
        self.flush()
        self._write_inputs()
        self.drain()

    def _cycle(self, now_ns, log_ns):
        """Run a cycle at ``now_ns``: begun now, solved now or with the next batch."""
        if not self.batch_steps:
            self._single_cycle(now_ns, log_ns)
            return
        core = self.core
        state = core.cycle_state(now_ns)  # solving the pending cycles does not change it
        if state != 'ok':
            if self._pending:
                self.flush()  # an unsolvable cycle clears the latest solution: keep the order
            core.begin_cycle(now_ns, state)  # a CycleResult: nothing to solve, publish or start
            return
        # Beginning a cycle is the core's book-keeping ('feed' time, with the input checks).
        pending = core.begin_cycle(now_ns, state)
        # A job would start after this cycle if it gives records: solve up to here first,
        # so that the job sees the inputs and solutions of this very cycle.
        due = core.signature_due() or core.diagnosis_due(now_ns) or core.withdrawal_due(now_ns)
        cycles = self._pending
        cycles.append((pending, log_ns, due))
        self._slots.append(len(self._writes))
        if due or len(cycles) >= self.batch_steps:
            self.flush()

    def flush(self):
        """Solve the pending cycles in one batch; finish them and write what waited for them.

        All in order: a deferred diagnostics message comes after the cycles
        begun before it are finished and before the later ones are: it reports
        what an unbatched replay would have reported at its time.
        """
        if not self._pending:
            return
        pending, writes, slots, deferred = self._pending, self._writes, self._slots, self._deferred
        self._pending, self._writes, self._slots, self._deferred = [], [], [], []
        core = self.core
        clock = time.perf_counter
        started = clock()
        cycles = [p for p, _, _ in pending]
        self.batches += 1
        batch = core.model.solve_batch(
            [p.load for p in cycles],
            [p.speed for p in cycles],
            [p.cage_angle for p in cycles],
            initial=cycles[0].initial,
            reference=core.solve_reference,
        )
        solved = clock()
        self.cycle_time_s = (solved - started) / len(cycles)  # a cycle's share of the batch
        # What finishing the cycles takes is 'cycle' time; the rest of what follows is 'write'
        # time, but for the diagnostics messages (their statuses are neither).
        problems = core.batch_problems(batch)
        records = core.batch_records(batch)
        for problem in filter(None, problems):
            self._count_reason('solver', problem)
        finishing = clock() - solved
        other = 0.0
        topics, datas, log_times = map(list, zip(*writes, strict=True)) if writes else ([], [], [])
        finished = 0  # steps finished in the core
        for at in deferred:  # the statuses after the cycles begun before it, as unbatched
            t0 = clock()
            begun = bisect.bisect_right(slots, at)
            core.finish_steps(batch, problems, finished, begun)
            finished = begun
            t1 = clock()
            item = datas[at]
            topics[at], datas[at], log_times[at] = self._diagnostics_record(
                item.time_ns, item.inputs, item.messages
            )
            finishing += t1 - t0
            other += clock() - t1
        t0 = clock()
        core.finish_steps(batch, problems, finished, len(cycles))
        finishing += clock() - t0
        predicted = [k for k, problem in enumerate(problems) if problem is None]
        if predicted:
            topics, datas, log_times = self._with_records(
                (topics, datas, log_times), records, predicted, slots, pending
            )
        self.timing['cycle'] += solved - started + finishing
        self.timing['write'] += clock() - solved - finishing - other
        if datas:
            self._queue(topics, datas, log_times)  # its own 'write' time when it drains
        last, log_ns, due = pending[-1]
        if due and problems[-1] is None:
            self._jobs(last.time_ns, log_ns)

    def _with_records(self, columns, records, predicted, slots, pending):
        """Insert the records of the ``predicted`` cycles into the (topics, datas, log times).

        Cycle ``k``'s records go before the entry at ``slots[k]``, in the order of
        ``records``; the JointStates of a topic, which have the same names every
        cycle, are encoded together.
        """
        topics, datas, log_times = columns
        width = len(records)
        count = len(topics)
        at = np.asarray(slots)[predicted]  # the predicted cycles' slots, ascending
        # Where each entry goes: after the records of the cycles at or before its slot.
        moved = np.arange(count) + width * np.searchsorted(at, np.arange(count), side='right')
        first = at + width * np.arange(len(at))  # each predicted cycle's first record
        size = count + width * len(at)
        out_topics, out_datas = np.empty(size, dtype=object), np.empty(size, dtype=object)
        out_log_times = np.empty(size, dtype=np.int64)
        out_topics[moved] = np.fromiter(topics, dtype=object, count=count)
        out_datas[moved] = np.fromiter(datas, dtype=object, count=count)
        out_log_times[moved] = log_times
        stamps = [pending[k][0].time_ns for k in predicted]
        cycle_log_times = [pending[k][1] for k in predicted]
        whole = len(predicted) == len(pending)
        for offset, (topic, (names, values)) in enumerate(records.items()):
            encoder = self._encoder(topic, names)
            chosen = values if whole else values[predicted]
            rows = encoder.encode_rows(stamps, chosen)
            if rows is None:
                encoded = encoder.encode_many(stamps, chosen)
            elif rows.shape[1] <= SMALL_ROW_BYTES:  # bytes copies, made in one C loop
                encoded = rows.view(f'V{rows.shape[1]}').ravel().tolist()
            else:  # views of one block: no bytes object (and no copy) a message
                size = rows.shape[1]
                flat = memoryview(rows.reshape(-1))
                encoded = [flat[k : k + size] for k in range(0, len(flat), size)]
            out_topics[first + offset] = self.out_topics[topic]
            out_datas[first + offset] = np.fromiter(encoded, dtype=object, count=len(encoded))
            out_log_times[first + offset] = cycle_log_times
        return out_topics.tolist(), out_datas.tolist(), out_log_times.tolist()

    def _single_cycle(self, now_ns, log_ns):
        started = time.perf_counter()
        result = self.core.cycle(now_ns)
        middle = time.perf_counter()
        self.timing['cycle'] += middle - started
        if result.solution is None:
            return
        self.cycle_time_s = middle - started
        if result.records is None:
            self._count_reason('solver', self.core.solution_problem or 'no result')
            return  # a failure: counted by the core, reported by its diagnostics
        for topic, (names, values) in result.records.items():
            self._write_named(topic, now_ns, log_ns, names, values)
        self.timing['write'] += time.perf_counter() - middle
        self._jobs(now_ns, log_ns)

    def _jobs(self, now_ns, log_ns):
        core = self.core
        for kind, topic in (('signature', 'signature'), ('diagnosis', 'fault')):
            started = time.perf_counter()
            try:
                work = core.signature_job() if kind == 'signature' else core.diagnosis_job(now_ns)
                if work is None:
                    continue
                record = (core.accept_signature if kind == 'signature' else core.accept_diagnosis)(
                    *work()
                )
            except Exception as exc:  # noqa: BLE001 - a failed job must not stop the replay (as live)
                entry = self.job_failures.setdefault(kind, [0, f'{type(exc).__name__}: {exc}'])
                entry[0] += 1
                continue
            finally:
                self.timing[kind] += time.perf_counter() - started
            if kind == 'signature':
                if record is None:
                    entry = self.job_failures.setdefault(
                        kind, [0, 'signature sweep did not converge']
                    )
                    entry[0] += 1
                    continue
                self.signatures += 1
            else:
                d = core.diagnosis
                self.diagnoses.append(_diagnosis_row((now_ns - self.source_start) * 1e-9, d))
                if d.assessed:
                    self.latest_diagnosis[d.level] = (d, now_ns)
            if record is not None:
                self._write_named(topic, now_ns, log_ns, *record)
        withdrawn = core.withdrawn_verdict(now_ns)
        if withdrawn is not None:  # the sensor failed: `fault` says 'not assessed', as live
            self._write_named('fault', now_ns, log_ns, *withdrawn)


def _output_name(path):
    path = Path(path)
    return path.stem if path.is_file() else path.name


def _prepare_out_dir(out_dir):
    """Create ``out_dir``, replacing an earlier replay's output there (never anything else)."""
    out_dir = Path(out_dir)
    if out_dir.exists():
        entries = {p.name for p in out_dir.iterdir()}
        ours = {'bag', 'summary.md', 'summary.json', 'inputs.png', 'sweep.png', 'envelope.png'}
        if entries - ours or (
            'bag' in entries
            and not (out_dir / 'bag' / 'metadata.yaml').exists()
            and any((out_dir / 'bag').iterdir())
        ):
            raise ReplayError(
                f'{out_dir} exists and is not the output of an earlier replay; '
                'choose another --out'
            )
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    return out_dir


@dataclasses.dataclass
class _Run:
    replayer: object
    first: Optional[int]  #: log time of the first and last input replayed [ns]
    last: Optional[int]
    ignored: int  #: messages of other topics
    read_error: str  #: ' after 1.234 s: ReaderError: ...' when reading failed, else ''


def _general_value(role, msg):
    """Return what :meth:`_Replayer.feed` takes for ``role``, from a deserialized message."""
    if role == 'speed':
        if hasattr(msg, 'velocity'):  # sensor_msgs/JointState
            return list(msg.name), list(msg.velocity)
        return float(msg.data)
    if role == 'load':
        f, m = msg.wrench.force, msg.wrench.torque
        stamp = msg.header.stamp
        return (
            msg.header.frame_id,
            (f.x, f.y, f.z),
            (m.x, m.y, m.z),
            stamp.sec * 1_000_000_000 + stamp.nanosec,
        )
    dims = msg.layout.dim
    return msg.data, dims[0].size if dims else None


#: Decoders of the input types that read only the fields the monitor uses, straight from the
#: CDR bytes: ~10x cheaper than building the full message with the general deserializer.
_FAST_DECODERS = {
    'std_msgs/msg/Float64': decode_float64,
    'geometry_msgs/msg/WrenchStamped': decode_wrench_stamped,
    'std_msgs/msg/Float64MultiArray': decode_float64_multi_array,
}


def _input_decoder(role, msgtype, deserialize):
    """``decode(raw)`` -> the value :meth:`_Replayer.feed` takes for ``role``.

    The fast decoder where there is one, else (or where it declines: another
    encoding, a malformed message) the general deserializer, which raises on
    what it cannot read.
    """
    fast = _FAST_DECODERS.get(msgtype)

    def general(raw):
        return _general_value(role, deserialize(raw, msgtype))

    if fast is None:
        return general

    def decode(raw):
        value = fast(raw)
        return general(raw) if value is None else value

    return decode


@contextlib.contextmanager
def _young_collections_every(allocations):
    """Run the block with Python's youngest-generation threshold at least ``allocations``.

    The cyclic garbage collector runs a young collection every 700 net
    allocations of container objects by default, and a full one (every object
    of the process: the type store, scipy, the model) every 100 of those;
    a replay allocates and frees a few tuples per message, which triggered ~45
    young collections and, now and then, a full one (~60 ms) per 60 s of bag.
    Its garbage goes by reference counting; the rare cycles are collected
    as before, later. The old threshold is put back on leaving (it is
    process-wide: other threads collect less often meanwhile, too).
    """
    with _GC_LOCK:  # replays in threads: the first sets it, the last puts the old one back
        if not _GC_SAVED:
            old = gc.get_threshold()
            _GC_SAVED.append(old)
            gc.set_threshold(max(old[0], allocations), *old[1:])
        _GC_SAVED.append(None)
    try:
        yield
    finally:
        with _GC_LOCK:
            _GC_SAVED.pop()
            if len(_GC_SAVED) == 1:
                gc.set_threshold(*_GC_SAVED.pop())


_GC_LOCK = threading.Lock()
_GC_SAVED = []  # [the threshold before, then one None per replay running]


def _run(
    source, inputs, values, out_dir, progress, batch_steps=BATCH_STEPS, core=None, history=True
):
    """Feed every input message of ``source`` to a new :class:`_Replayer`.

    ``core``: a new MonitorCore of ``values`` to run it (default: one made here).
    ``history``: keep the inputs' history for the report (``_Replayer.history``).
    The output bag is closed on return.
    """
    with _young_collections_every(REPLAY_GC_THRESHOLD):
        return _run_collecting_less(
            source, inputs, values, out_dir, progress, batch_steps, core, history
        )


def _run_collecting_less(source, inputs, values, out_dir, progress, batch_steps, core, history):
    reader = source.reader
    connections = [c for c in reader.connections if c.topic in inputs.topics.values()]
    role_of = {
        c.id: role for c in connections for role, t in inputs.topics.items() if c.topic == t
    }
    route = {c.id: (c.topic, role_of[c.id]) for c in connections}  # what to write, what to feed
    vibration = {cid for cid, role in role_of.items() if role == 'vibration'}
    decoders = {
        c.id: _input_decoder(role_of[c.id], c.msgtype, reader.deserialize) for c in connections
    }
    ignored = sum(c.msgcount for c in reader.connections if c.id not in role_of)
    replayer = _Replayer(source, inputs, values, out_dir, batch_steps, core, history)
    # The sensor checks of a batch's vibration blocks, made for all of them at once.
    check_blocks = bool(vibration) and replayer.core.values['vibration.checks_enabled']
    start, span = reader.start_time, max(reader.end_time - reader.start_time, 1)
    first = last = None
    read_error = ''
    count = 0
    try:
        feed = replayer.feed
        timing = replayer.timing
        # Batches of messages (a chunk's worth) read and decoded at once, then fed in order.
        batches = message_batches(reader, connections)
        error = None
        while error is None:
            t0 = time.perf_counter()
            try:
                batch = next(batches)
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - damage found while reading: keep what came before
                error = exc
                batch = ()
            decoded = []
            try:
                for connection, _, raw in batch:
                    decoded.append(decoders[connection.id](raw))
            except Exception as exc:  # noqa: BLE001 - a message that does not parse: the same
                error = exc
            t1 = time.perf_counter()
            timing['read'] += t1 - t0
            if check_blocks and decoded:
                _check_blocks(batch, decoded, vibration, replayer.core.sensor_limits)
                t2 = time.perf_counter()
                timing['checks'] += t2 - t1
                t1 = t2
            staged = sum(timing.values())  # what the stages below take is not 'feed'
            # Each input is copied to the output (replayer.write_input, inlined: one call a
            # message less) before it is fed: it goes before the records of the cycle it starts.
            if progress is None:
                for (connection, log_ns, raw), msg in zip(batch, decoded, strict=False):
                    topic, role = route[connection.id]
                    replayer._writes.append((topic, raw, log_ns))
                    feed(role, msg, log_ns)
            else:
                for (connection, log_ns, raw), msg in zip(batch, decoded, strict=False):
                    topic, role = route[connection.id]
                    replayer._writes.append((topic, raw, log_ns))
                    feed(role, msg, log_ns)
                    count += 1
                    if count % PROGRESS_EVERY == 0:
                        progress((log_ns - start) / span)
            replayer.inputs_written()
            timing['feed'] += time.perf_counter() - t1 - (sum(timing.values()) - staged)
            if decoded:
                first = batch[0][1] if first is None else first
                last = batch[len(decoded) - 1][1]
        if error is not None:
            at = '' if last is None else f' after {(last - start) * 1e-9:.3f} s'
            read_error = f'{at}: {type(error).__name__}: {error}'
        replayer.finish()
    finally:
        try:
            replayer.drain()  # what was queued before an error, too (nothing after finish)
        finally:
            replayer.recorder.close()
    return _Run(replayer, first, last, ignored, read_error)


_CONNECTION, _ID = operator.itemgetter(0), operator.attrgetter('id')


def _check_blocks(batch, decoded, vibration, limits):
    """Give each decoded vibration block of ``batch`` its sensor checks (``sensor_problems``).

    ``decoded[k]`` becomes (samples, size, (extremes, sensor problem)), what
    MonitorCore.on_vibration takes as checked; blocks of one length are checked together.
    """
    by_length = {}
    # The places of the vibration blocks among the decoded messages, found without a
    # Python step per message (a chunk holds ~10 other messages per block).
    places = itertools.compress(
        range(len(decoded)),
        map(vibration.__contains__, map(_ID, map(_CONNECTION, batch))),
    )
    for k in places:
        samples = np.asarray(decoded[k][0], dtype=float)
        if samples.ndim == 1 and len(samples):
            by_length.setdefault(len(samples), []).append((k, samples))
    for blocks in by_length.values():
        # The rows one after the other, as np.stack gives them (without its per-row steps).
        rows = np.concatenate([samples for _, samples in blocks]).reshape(len(blocks), -1)
        checked = sensor_problems(rows, limits)
        for (k, _), result in zip(blocks, checked, strict=True):
            decoded[k] = (decoded[k][0], decoded[k][1], result)


def _vibration_rate(source, inputs, values, given, notices):
    """Return the settings with the bag's vibration rate if none was given, and its source."""
    topic = inputs.topics['vibration']
    connection = next(c for c in source.reader.connections if c.topic == topic)
    try:
        measured = measure_vibration_rate(source.reader, connection)
    except Exception as exc:  # noqa: BLE001 - a damaged bag: the replay says what is wrong
        measured = MeasuredRate(math.nan, 0, 0.0, f'{type(exc).__name__}: {exc}')
    rate = values['vibration_sample_rate_hz']
    if given:
        if math.isfinite(measured.rate_hz) and abs(rate / measured.rate_hz - 1) > RATE_TOLERANCE:
            notices.append(
                f'the given vibration sample rate {rate:g} Hz differs from the bag\'s '
                f'{measured.rate_hz:g} Hz ({measured.blocks} messages over '
                f'{measured.span_s:.2f} s of log time) by {(rate / measured.rate_hz - 1):+.1%}'
            )
        return values, 'given'
    if not math.isfinite(measured.rate_hz):
        notices.append(
            f'the vibration sample rate cannot be measured in the bag ({measured.reason}): '
            f'the default {rate:g} Hz is used (give it with --vibration-rate)'
        )
        return values, 'default'
    values = {**values, 'vibration_sample_rate_hz': measured.rate_hz}
    check_settings(values)  # e.g. too short a window at this rate: the ConfigError names it
    return values, 'from the bag'


#: The settings build_model reads (acbb_ros.monitor.settings): a core whose settings differ
#: from the wanted ones in none of these can take them with MonitorCore.apply and its model.
def _model_setting(name):
    return name in ('bearing', 'defect_enabled') or name.startswith(('defect.', 'model.'))


def _core_for(core, values):
    """Return a core of ``values``: ``core``, given them if its model is theirs; else None.

    ``core`` has run nothing yet; ``MonitorCore.apply`` then sets it up as a new one of
    ``values`` would be, without building the same BearingModel again (~2.5 ms).
    """
    if values == core.values:
        return core
    keys = values.keys() | core.values.keys()
    if any(_model_setting(k) and values.get(k) != core.values.get(k) for k in keys):
        return None
    core.apply(core.model, check_settings(values))
    return core


def _with_other(timing, elapsed):
    """Return ``timing`` with 'other': what of ``elapsed`` [s] is in none of its stages."""
    return {**timing, 'other': max(elapsed - sum(timing.values()), 0.0)}


def _trouble(replayer):
    """Why a replay is no result: most of an input's messages rejected, most cycles failed."""
    c = replayer.core.counters
    problems = []
    for role, count in replayer.messages.items():
        rejected = c.rejected.get(role, 0)
        if count and rejected > TROUBLE_SHARE * count:
            problems.append(
                f'most {role} messages rejected ({rejected}/{count}): {replayer.top_reason(role)}'
            )
    solved = c.predictions + c.failures
    if solved and c.failures > TROUBLE_SHARE * solved:
        problems.append(
            f'most cycles failed ({c.failures}/{solved}): {replayer.top_reason("solver")}'
        )
    if not problems and c.cycles and not c.predictions:
        problems.append(
            f'no predictions in {c.cycles} cycles ({c.last_rejection or "no usable inputs"})'
        )
    return '; '.join(problems)


def replay_bag(
    bag,
    out_dir,
    settings=None,
    *,
    topics=None,
    namespace=None,
    report=True,
    progress: Optional[Callable[[float], None]] = None,
    batch_steps=BATCH_STEPS,
) -> ReplayResult:
    """
    Replay one bag through the monitor core; write the output bag and the report into ``out_dir``.

    Parameters
    ----------
    bag : str or Path
        Bag folder, ``.mcap`` or ``.db3`` file.
    out_dir : str or Path
        Folder for ``bag/`` and the report (created; an earlier replay's
        output there is replaced).
    settings : dict, optional
        Monitor settings (:data:`acbb_ros.monitor.SETTINGS` names); missing
        ones take the replay defaults (``cycle_trigger: load``).
    topics, namespace
        Input topic choice, see :func:`find_inputs`.
    report : bool
        Also write the report files.
    progress : callable, optional
        Called with the fraction of the bag's time replayed, now and then.
    batch_steps : int
        Most cycles solved in one batch (default :data:`BATCH_STEPS`); 0
        solves every cycle on its own, as the live node does. Both give the
        same outputs to solver tolerance.

    Returns
    -------
    ReplayResult
        ``damage`` says what was wrong with a damaged bag that was replayed
        up to the damage.

    Raises
    ------
    ReplayError
        Nothing could be replayed (see :func:`find_inputs`, :class:`BagSource`).
    ConfigError
        Impossible settings.

    """
    values = {**DEFAULTS, 'cycle_trigger': DEFAULT_TRIGGER, **(settings or {})}
    core = MonitorCore(values)  # settings errors before any output is created
    if isinstance(batch_steps, bool) or not isinstance(batch_steps, int) or batch_steps < 0:
        raise ConfigError('batch_steps', f'must be a whole number >= 0, got {batch_steps!r}')
    topics = dict(topics or {})
    if values['speed_joint'] and 'speed' not in topics:
        topics['speed'] = JOINT_STATES_TOPIC
    # With a static load the bag needs no load topic (one there is ignored, and said so).
    required = ('speed',) if values['static_load.enabled'] else REQUIRED_ROLES
    started = time.perf_counter()
    with BagSource(bag) as source:
        inputs = find_inputs(source.available(), topics, namespace, required)
        notices = []
        rate_source = ''
        if 'vibration' in inputs.topics:
            values, rate_source = _vibration_rate(
                source, inputs, values, 'vibration_sample_rate_hz' in (settings or {}), notices
            )
        out_dir = _prepare_out_dir(out_dir)
        # The core that checked the settings runs the replay if they are still those, or
        # differ only in what its model does not depend on (the bag's vibration rate).
        run = _run(
            source,
            inputs,
            values,
            out_dir,
            progress,
            batch_steps,
            _core_for(core, values),
            history=report,  # only the report reads it
        )
        if run.read_error and source.storage == 'mcap' and not source.salvaged:
            # rosbags opened the bag but a chunk is bad (it decompresses chunks
            # ahead, so the error can come before any message): start again
            # from a salvaged copy, which skips what is damaged and keeps the rest.
            try:
                source.salvage(f'read error{run.read_error}')
            except ReplayError:
                pass  # nothing better to be had: keep what was read before the error
            else:
                inputs = find_inputs(source.available(), topics, namespace, required)
                out_dir = _prepare_out_dir(out_dir)
                run = _run(source, inputs, values, out_dir, progress, batch_steps, history=report)
        replayer = run.replayer
        damage = '; '.join(
            filter(None, (source.damage, run.read_error and f'read error{run.read_error}'))
        )
        elapsed = time.perf_counter() - started
        c = replayer.core.counters
        result = ReplayResult(
            bag=str(bag),
            name=Path(out_dir).name,
            out_dir=str(out_dir),
            output_bag=str(replayer.bag_dir),
            damage=damage,
            storage=source.storage,
            namespace=inputs.namespace or '/',
            topics=dict(inputs.topics),
            start_ns=int(replayer.source_start),
            duration_s=0.0 if run.first is None else (run.last - run.first) * 1e-9,
            elapsed_s=elapsed,
            messages=dict(replayer.messages),
            ignored_messages=int(run.ignored),
            cycles=c.cycles,
            predictions=c.predictions,
            failures=c.failures,
            rejected=dict(c.rejected),
            rejection_examples=tuple(replayer.rejection_examples),
            signatures=replayer.signatures,
            diagnoses=tuple(replayer.diagnoses),
            job_failures={k: list(v) for k, v in replayer.job_failures.items()},
            verdict=verdict_of(replayer.diagnoses),
            sensor_fault_blocks=replayer.core.sensor_faults,
            sensor_fault=replayer.core.first_sensor_fault,
            timing=_with_other(replayer.timing, elapsed),
            batches=replayer.batches,
            settings=dict(values),
            notices=tuple(notices + replayer.notices),
            vibration_rate_source=rate_source,
            trouble=_trouble(replayer),
        )
        if progress is not None:
            progress(1.0)
        if report:
            files = write_report(result, replayer)
            result = dataclasses.replace(result, files=tuple(files))
    return result
