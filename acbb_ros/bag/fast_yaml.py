"""
rosbags' metadata YAML read with libyaml where that gives what rosbags' own loader gives.

rosbags parses a bag's ``metadata.yaml`` and every MCAP channel's
``offered_qos_profiles`` text with ``ruamel.yaml`` (``YAML(typ='safe')``,
pure Python here: no C extension for this ruamel): ~8 ms for a small bag's
metadata, ~20 ms of opening a 3-topic bag, a fixed cost of every replay.
:func:`libyaml_for_rosbags` lets rosbags read them with PyYAML's libyaml
parser instead, for as long as it opens a bag.

The two loaders follow different YAML versions (PyYAML 1.1, ruamel 1.2:
``yes`` is a bool in one, a string in the other; ``012`` is 10 or 12; ...),
so a document is taken from libyaml only when nothing in it can differ:
every plain scalar resolves to the same tag under both resolvers (ruamel's
own resolver is asked), and is a string, null, bool in the spelling both
share, a decimal integer without leading zeros or underscores, or a
decimal fraction; no explicit tags beyond those, no merge keys, no
duplicate keys (ruamel refuses them), no ``%YAML`` directive, no anchor or
alias, no character YAML does not allow in a stream. Anything else,
and any error, goes to ruamel itself, which then gives its own result or
error. rosbag2's metadata (names, types, integers, QoS words) always takes
the fast route.
"""

from __future__ import annotations

import contextlib
import functools
import re
import threading

import yaml

_STR, _NULL, _BOOL, _INT, _FLOAT = (
    f'tag:yaml.org,2002:{name}' for name in ('str', 'null', 'bool', 'int', 'float')
)
_MAP, _SEQ = 'tag:yaml.org,2002:map', 'tag:yaml.org,2002:seq'
#: Plain scalars of a tag that both versions construct alike (None: any that both resolve so).
_SAME_VALUES = {
    _STR: None,
    _NULL: None,
    _BOOL: re.compile(r'(?:true|True|TRUE|false|False|FALSE)\Z'),
    _INT: re.compile(r'[-+]?(?:0|[1-9][0-9]*)\Z'),
    _FLOAT: re.compile(r'[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z'),
}
#: Text that ruamel alone reads: an anchor or alias anywhere (the loaders disagree on what
#: belongs to its name: ``&0:`` is an anchor on a key in one, the anchor ``0:`` in the other),
#: and characters YAML does not allow in a stream (ruamel refuses some that libyaml takes).
_RUAMEL_ONLY = re.compile(
    '[&*]|[^\x09\x0a\x0d\x20-\x7e\x85\xa0-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]'
)
_LOADER = getattr(yaml, 'CSafeLoader', None)
_LOCK = threading.Lock()


class _Differs(Exception):
    """The document may read differently in YAML 1.1 and 1.2: ruamel reads it."""


@functools.lru_cache(maxsize=1)
def _ruamel_resolver():
    from ruamel.yaml.nodes import ScalarNode
    from ruamel.yaml.resolver import VersionedResolver

    return VersionedResolver(), ScalarNode


@functools.lru_cache(maxsize=4096)  # a metadata text repeats its QoS words and numbers
def _ruamel_tag(value):
    """Return the tag ruamel's (YAML 1.2) resolver gives a plain scalar ``value``."""
    resolver, node = _ruamel_resolver()
    return str(resolver.resolve(node, value, (True, False)))


def _check(root):
    """Raise :class:`_Differs` unless every node of ``root`` reads alike in both loaders."""
    seen, stack = set(), [root]
    while stack:
        node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.ScalarNode):
            same = _SAME_VALUES.get(node.tag, _check)
            if same is _check:
                raise _Differs(node.tag)
            if not node.style:  # plain (libyaml: '', PyYAML: None): resolved per version
                if _ruamel_tag(node.value) != node.tag:
                    raise _Differs(node.value)
                if same is not None and not same.match(node.value):
                    raise _Differs(node.value)
        elif isinstance(node, yaml.SequenceNode):
            if node.tag != _SEQ:
                raise _Differs(node.tag)
            stack.extend(node.value)
        elif isinstance(node, yaml.MappingNode):
            if node.tag != _MAP:
                raise _Differs(node.tag)
            keys = set()
            for key, value in node.value:
                if not isinstance(key, yaml.ScalarNode):
                    raise _Differs('a key that is not a scalar')
                keys.add(_key(key))
                stack += (key, value)
            if len(keys) != len(node.value):
                raise _Differs('duplicate keys')
        else:
            raise _Differs(type(node).__name__)


def _key(node):
    """Return what a key scalar constructs to in both loaders (for the duplicate test)."""
    if node.tag == _BOOL:
        return node.value.lower() == 'true'
    if node.tag == _INT:
        return int(node.value)
    if node.tag == _FLOAT:
        return float(node.value)
    if node.tag == _NULL:
        return None
    return node.value


def load(text):
    """Return ``YAML(typ='safe').load(text)`` of ruamel, through libyaml where they agree."""
    if _LOADER is not None and '%YAML' not in text and not _RUAMEL_ONLY.search(text):
        try:
            loader = _LOADER(text)
            try:
                node = loader.get_single_node()
                if node is not None:
                    _check(node)
                    return loader.construct_document(node)
            finally:
                loader.dispose()
        except Exception:  # noqa: BLE001, S110 - _Differs or an error: ruamel decides
            pass
    from ruamel.yaml import YAML

    return YAML(typ='safe').load(text)


class _YAML:
    """Stands for ruamel's ``YAML`` in rosbags' metadata modules: ``load`` through :func:`load`."""

    def __init__(self, *args, **kwargs):
        self._args, self._kwargs, self._yaml = args, kwargs, None
        self._safe = not args and kwargs == {'typ': 'safe'}

    def load(self, stream):
        if self._safe and isinstance(stream, str):
            return load(stream)
        return self._ruamel().load(stream)

    def _ruamel(self):
        if self._yaml is None:
            from ruamel.yaml import YAML

            self._yaml = YAML(*self._args, **self._kwargs)
        return self._yaml

    def __getattr__(self, name):
        if name.startswith('_'):
            raise AttributeError(name)
        return getattr(self._ruamel(), name)


@contextlib.contextmanager
def libyaml_for_rosbags():
    """Let rosbags read metadata and QoS texts through :func:`load` in this block.

    For opening a reader. The modules' ``YAML`` is swapped and put back
    (under a lock: one block at a time in a process); another thread's
    rosbags reading at the same time gets the same values either way.
    """
    try:
        from rosbags.rosbag2 import metadata, reader
    except ImportError:  # pragma: no cover - rosbags laid out differently: nothing to swap
        yield
        return
    modules = [m for m in (metadata, reader) if hasattr(m, 'YAML')]
    with _LOCK:
        saved = [m.YAML for m in modules]
        for module in modules:
            module.YAML = _YAML
        try:
            yield
        finally:
            for module, original in zip(modules, saved, strict=True):
                module.YAML = original
