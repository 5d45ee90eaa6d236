"""Finding the monitor's input topics in a bag.

They are in the root namespace or in the one namespace that holds them.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Optional
from acbb_ros.bag.cdr import typestore
from acbb_ros.errors import ReplayError
from acbb_ros.monitor.contract import normalise_namespace, INPUT_ROLES, INPUT_TYPES, REQUIRED_ROLES

# --------------------------------------------------------------------------
# Finding the input topics


@dataclasses.dataclass(frozen=True)
class InputTopics:
    """The input topics of one bag."""

    namespace: str  #: '' (root) or e.g. '/rig/bearing'; the outputs go there too
    topics: dict  #: role -> absolute topic name (no 'vibration' key when there is none)
    types: dict  #: role -> message type


def _parent(topic):
    return topic.rsplit('/', 1)[0]


def find_inputs(
    available: Mapping[str, Optional[str]],
    requested: Mapping[str, str] = None,
    namespace: Optional[str] = None,
    required=REQUIRED_ROLES,
) -> InputTopics:
    """
    Pick the input topics of a bag and check their types.

    Parameters
    ----------
    available : mapping
        Topic name -> message type of every topic in the bag (None when a
        topic has several types).
    requested : mapping, optional
        Role ('speed', 'load', 'vibration') -> topic name. An absolute name
        is taken as is; a relative one (the default is the role itself) is
        looked up in ``namespace``, or in the one namespace of the bag that
        holds the relative speed and load names.
    namespace : str, optional
        Namespace to look relative names up in ('' or '/' for the root).
    required : tuple of str
        Roles the bag must have (default speed and load; the others are
        optional unless requested).

    Raises
    ------
    ReplayError
        No namespace has the inputs, several do (and none was chosen), a
        chosen topic is missing, or a topic's type is not one the role can
        be read from.

    """
    names = {role: role for role in INPUT_ROLES}
    unknown = sorted(set(requested or {}) - set(INPUT_ROLES))
    if unknown:
        raise ReplayError(
            f'--topics: unknown role {unknown[0]!r} (roles: {", ".join(INPUT_ROLES)})'
        )
    names.update({role: name.strip() for role, name in (requested or {}).items()})
    for role, name in names.items():
        if not name.strip('/'):
            raise ReplayError(f'--topics: empty topic name for {role}')
    listing = ', '.join(f'{t} ({m})' for t, m in sorted(available.items())) or 'none'
    if namespace is not None:
        ns = normalise_namespace(namespace)
    elif names['load'].startswith('/'):
        ns = _parent(names['load'])
    elif names['speed'].startswith('/'):
        ns = _parent(names['speed'])
    else:
        found = None
        for role in required:
            name = names[role]
            here = {
                topic[: -len(name) - 1]
                for topic in available
                if topic == '/' + name or topic.endswith('/' + name)
            }
            found = here if found is None else found & here
        if not found:
            which = ' and '.join(repr(names[role]) for role in required)
            raise ReplayError(
                f'no namespace holds {"both " if len(required) > 1 else "the "}{which} '
                f'topic{"s" if len(required) > 1 else ""} '
                f'(topics in the bag: {listing}); name them with --topics'
            )
        if len(found) > 1:
            choices = ', '.join(n or '/' for n in sorted(found))
            raise ReplayError(
                f'the bag holds the inputs in several namespaces: {choices}; pick one with '
                f'--namespace NS or --topics speed=NS/{names["speed"]},load=NS/{names["load"]},'
                f'vibration=NS/{names["vibration"]}'
            )
        ns = found.pop()
    topics, types = {}, {}
    for role in INPUT_ROLES:
        name = names[role]
        topic = name if name.startswith('/') else f'{ns}/{name}'
        if topic not in available:
            if role not in required and role not in (requested or {}):
                continue  # optional: vibration (predictions only), load (a static one)
            raise ReplayError(
                f'{role} topic {topic} is not in the bag (topics in the bag: {listing})'
            )
        msgtype = available[topic]
        if msgtype not in INPUT_TYPES[role]:
            known = msgtype is not None and msgtype in typestore().types
            what = (
                'several types'
                if msgtype is None
                else f'type {msgtype}'
                + ('' if known else ', a type unknown to ROS 2 Jazzy\'s standard messages')
            )
            raise ReplayError(
                f'{role} topic {topic} has {what}; {role} is read from '
                f'{" or ".join(INPUT_TYPES[role])} (choose the topic with --topics {role}=NAME)'
            )
        topics[role], types[role] = topic, msgtype
    return InputTopics(ns, topics, types)


def parse_topics_option(text):
    """``speed=NAME,load=NAME,vibration=NAME`` (any subset) -> {role: name}."""
    result = {}
    for item in filter(None, (part.strip() for part in (text or '').split(','))):
        role, sep, name = item.partition('=')
        if not sep or not role.strip() or not name.strip():
            raise ReplayError(f'--topics: expected ROLE=NAME, got {item!r}')
        result[role.strip()] = name.strip()
    return result
