"""
Opening an input bag with rosbags' AnyReader, or a recovered copy of a damaged one.

Every kind of damage goes through the one recovery route, :func:`acbb_ros.bag.salvage.salvage`:
a file cut short or never closed yields every record before the damage; a closed file with bad
chunks yields every intact chunk (its summary supplies the channels and the chunk index).
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path
from acbb_ros.bag.cdr import JazzyOnDemand
from acbb_ros.errors import ReplayError
from acbb_ros.bag.fast_yaml import libyaml_for_rosbags
from acbb_ros.bag.salvage import salvage
from acbb_ros.bag.writer import RecordingError, load_yaml, message_definition
from acbb_ros.errors import ConfigError
from rosbags.highlevel import AnyReader
from rosbags.interfaces import MessageDefinitionFormat

# --------------------------------------------------------------------------
# Opening a bag, salvaging a damaged one


class _Entered:
    """An ``ExitStack`` stand-in for readers entered already (:class:`OwnTypesReader`)."""

    @staticmethod
    def enter_context(context):
        return context


class OwnTypesReader(AnyReader):
    """
    rosbags' ``AnyReader``, whose type store is made when it is first used.

    ``AnyReader.open`` parses the message definition of every connection,
    registers the types (a Python class each) and checks the connections'
    RIHS01 digests against them: ~5 ms in a fresh process, for a store that
    a replay, which decodes its inputs itself, rarely needs. A bag whose
    connections all carry the very definitions and digests that this package
    writes (:func:`acbb_ros.bag.writer.message_definition`, the Jazzy
    definitions and rosbags' own digests of them: the check passes by
    construction) opens without them; the first use of :attr:`typestore`
    (e.g. ``deserialize``) then runs ``AnyReader``'s own making and check of
    the store. Any other bag opens exactly as ``AnyReader`` opens it.
    """

    _deferred = False  # the type store is to be made on first use

    @property
    def typestore(self):
        if self._deferred:
            self._deferred = False
            connections, stack = self.connections, self.stack
            self.stack = _Entered()  # AnyReader._open enters the readers: they are open
            try:
                super()._open()
            finally:
                self.stack, self.connections = stack, connections
        return self._typestore

    @typestore.setter
    def typestore(self, store):
        self._typestore = store

    def _open(self):
        for reader in self.readers:
            self.stack.enter_context(reader)
        connections = [y for x in self.readers for y in x.connections]
        if self.is2 and connections and all(map(_own_definition, connections)):
            self.connections = connections
            self._deferred = True
            return
        stack = self.stack
        self.stack = _Entered()
        try:
            super()._open()
        finally:
            self.stack = stack

    def close(self):
        self._deferred = False
        super().close()


def _own_definition(connection):
    """Whether ``connection`` has the definition text and digest this package writes."""
    if connection.msgdef.format != MessageDefinitionFormat.MSG:
        return False
    try:
        return message_definition(connection.msgtype) == (
            connection.msgdef.data,
            connection.digest,
        )
    except ConfigError:  # a type outside the Jazzy set
        return False


def offered_qos_of(reader, topic):
    """
    Return the offered QoS of ``topic`` in an open rosbags reader, as rosbag2 v9 mappings.

    The profiles of every connection of the topic, in order, duplicates
    dropped; ``[]`` when the bag has none (an old or a foreign bag).
    """
    from rosbags.rosbag2.metadata import dump_qos_v9

    profiles = []
    for connection in reader.connections:
        if connection.topic != topic:
            continue
        for profile in dump_qos_v9(list(getattr(connection.ext, 'offered_qos_profiles', []))):
            if profile not in profiles:
                profiles.append(profile)
    return profiles


def _mcap_files(path):
    if path.is_file():
        return [path] if path.suffix == '.mcap' else []
    return sorted(path.glob('*.mcap'))


def _unlisted_segments(path):
    """MCAP files of a bag folder that metadata.yaml does not list.

    For example a killed recording's last segment.
    """
    meta = path / 'metadata.yaml'
    if not path.is_dir() or not meta.is_file():
        return []
    try:
        info = load_yaml(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        listed = {Path(p).name for p in info.get('relative_file_paths') or ()}
    except Exception:  # noqa: BLE001 - a bad metadata.yaml is rosbags' error to report
        return []
    return [p for p in _mcap_files(path) if p.name not in listed]


@dataclasses.dataclass(frozen=True)
class _Recovery:
    messages: int  #: messages recovered into the clean copy
    findings: tuple  #: what is damaged, one text per finding
    first_ns: int
    last_ns: int
    where: str  #: 'before the damage' or 'outside the damaged chunks'


def _salvage(path, target, problem, on_error):
    """Recover ``path`` into ``target`` with :func:`acbb_ros.bag.salvage.salvage` (one route)."""
    try:
        report = salvage(path, target)
    except (RecordingError, OSError) as exc:
        on_error()
        raise ReplayError(
            f'{path}: cannot read the bag ({problem}), and salvage failed: {exc}'
        ) from exc
    findings = []
    for seg in report.segments:
        findings += [f'{seg.path.name}: {text}' for text in seg.damaged_chunks]
        if not seg.complete:
            findings.append(f'{seg.path.name}: {seg.problem}')
    if not findings and _unlisted_segments(path):
        findings = [problem]
    cut = any(not seg.complete for seg in report.segments)
    first = report.first_log_time_ns or 0
    return _Recovery(
        report.message_count,
        tuple(findings),
        first,
        report.last_log_time_ns or first,
        'before the damage' if cut else 'outside the damaged chunks',
    )


class BagSource:
    """
    An open input bag: rosbags' AnyReader on the bag, or on a salvaged copy of a damaged one.

    Attributes
    ----------
    damage : str
        What is wrong with the bag ('' when it is intact); then the reader
        holds every message that could be recovered.
    storage : str
        'mcap' or 'sqlite3'.

    """

    def __init__(self, path):
        self.path = Path(path)
        self.damage = ''
        self._temporary = None
        self.reader = None
        if not self.path.exists():
            raise ReplayError(f'{self.path}: no such bag (file or folder)')
        self.storage = 'mcap' if _mcap_files(self.path) else 'sqlite3'

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def open(self):

        unlisted = _unlisted_segments(self.path)
        problem = None
        if not unlisted:
            try:
                self.reader = OwnTypesReader([self.path], default_typestore=JazzyOnDemand())
                with libyaml_for_rosbags():
                    self.reader.open()
                return
            except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds; judged below
                self.reader = None
                problem = f'{type(exc).__name__}: {exc}' if not str(exc) else str(exc)
        else:
            problem = (
                f'{", ".join(p.name for p in unlisted)} not listed in metadata.yaml '
                '(a killed recording)'
            )
        if self.storage != 'mcap':
            raise ReplayError(f'{self.path}: cannot read the bag: {problem}')
        self._open_salvaged(problem)

    @property
    def salvaged(self):
        """True when the reader reads a salvaged copy."""
        return self._temporary is not None

    def salvage(self, problem):
        """Read a salvaged copy from now on.

        Called after ``problem`` showed while reading the bag itself.
        """
        if self.reader is not None:
            self.reader.close()
            self.reader = None
        self._open_salvaged(problem)

    def _open_salvaged(self, problem):
        self._temporary = Path(tempfile.mkdtemp(prefix='acbb-replay-salvage-'))
        target = self._temporary / 'bag'
        recovery = _salvage(self.path, target, problem, self.close)
        if not recovery.findings:
            self.close()
            raise ReplayError(f'{self.path}: cannot read the bag: {problem}')
        findings = '; '.join(recovery.findings)
        if recovery.messages == 0:
            self.close()
            raise ReplayError(f'{self.path}: damaged ({findings}); no message could be recovered')
        self.damage = (
            f'damaged bag ({findings}); replayed the {recovery.messages} messages readable '
            f'{recovery.where}, {(recovery.last_ns - recovery.first_ns) * 1e-9:.2f} s'
        )
        try:
            self.reader = OwnTypesReader([target], default_typestore=JazzyOnDemand())
            with libyaml_for_rosbags():
                self.reader.open()
        except Exception as exc:  # noqa: BLE001
            self.close()
            raise ReplayError(
                f'{self.path}: {self.damage}, but the recovered copy cannot be read: {exc}'
            ) from exc

    def close(self):
        if self.reader is not None:
            try:
                self.reader.close()
            except Exception:  # noqa: BLE001 - closing a half-open reader
                pass
            self.reader = None
        if self._temporary is not None:
            shutil.rmtree(self._temporary, ignore_errors=True)
            self._temporary = None

    def available(self):
        """{topic: type or None (several types)} of the bag."""
        out = {}
        for connection in self.reader.connections:
            previous = out.get(connection.topic, connection.msgtype)
            out[connection.topic] = connection.msgtype if previous == connection.msgtype else None
        return out
