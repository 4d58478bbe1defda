"""Message types of a bag: name normalisation and CDR decoders built from the bag's own definitions.

Each channel is decoded with, in this order, the definition embedded in the bag
(MCAP schema or rosbag2 ``message_definitions`` row, ``ros2msg`` or ``ros2idl``)
and the built-in ROS 2 Jazzy definition of the same name. The first candidate
that decodes the channel's first message (rosbags checks the CDR size) is kept
for the rest of the channel, so a wrong or placeholder definition in the bag
(rosbag2's own test bags have some) falls back to the standard type.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

from .errors import BagReadError, one_line

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

_IDL_SEPARATOR = '=' * 80 + '\n'
_SERVICE_EVENT_TYPE = re.compile(r'[^/]+/srv/[^/]+_Event')

# The ROS 2 interface packages whose Python modules may be imported to publish a bag's
# messages: the core and common_interfaces packages (and tf2_msgs where installed). A type
# name comes from the bag (metadata.yaml, MCAP schema), so it is never imported unless its
# package is one of these: importing an arbitrary module name runs that module's code.
ROS_MESSAGE_PACKAGES = frozenset({
    'action_msgs', 'actionlib_msgs', 'builtin_interfaces', 'diagnostic_msgs', 'geometry_msgs',
    'lifecycle_msgs', 'nav_msgs', 'rcl_interfaces', 'rosgraph_msgs', 'sensor_msgs', 'service_msgs',
    'shape_msgs', 'statistics_msgs', 'std_msgs', 'stereo_msgs', 'tf2_msgs', 'trajectory_msgs',
    'type_description_interfaces', 'unique_identifier_msgs', 'visualization_msgs',
})
_MESSAGE_TYPE = re.compile(r'([a-z][a-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)')
_MAX_SHOWN = 80


def normalise_type_name(name: str) -> str:
    """``pkg/Type`` (legacy, no interface kind) -> ``pkg/msg/Type``; other names unchanged."""
    name = name.strip()
    parts = name.split('/')
    if len(parts) == 2 and all(parts):
        return f'{parts[0]}/msg/{parts[1]}'
    return name


def known_message_type(msgtype: str) -> tuple[str, str]:
    """``(package, Name)`` of ``pkg/msg/Name`` (or legacy ``pkg/Name``) in :data:`ROS_MESSAGE_PACKAGES`.

    BagReadError (one line, the name shown safely) for any other name: wrong syntax, a
    service or action, or a package outside the allow-list. Nothing is imported here."""
    name = normalise_type_name(msgtype) if isinstance(msgtype, str) else ''
    match = _MESSAGE_TYPE.fullmatch(name)
    if match is None:
        raise BagReadError(f'message type {shown_type(msgtype)} is not a ROS 2 message name (package/msg/Name)')
    if match.group(1) not in ROS_MESSAGE_PACKAGES:
        raise BagReadError(f'message type {shown_type(msgtype)} is not from a known ROS 2 message package')
    return match.group(1), match.group(2)


def shown_type(msgtype: object) -> str:
    """A type name from a bag, quoted for a one-line message (control characters escaped, shortened)."""
    text = repr(str(msgtype))
    return text if len(text) <= _MAX_SHOWN else text[:_MAX_SHOWN - 4] + "...'"


def is_service_event(topic: str, msgtype: str) -> bool:
    """A rosbag2 service-introspection channel (``…/_service_event``, ``pkg/srv/X_Event``)."""
    return topic.endswith('/_service_event') or bool(_SERVICE_EVENT_TYPE.fullmatch(msgtype))


@dataclass(frozen=True)
class ChannelInfo:
    """What a storage file says about one channel (topic) before any message is decoded."""

    topic: str
    msgtype: str  # normalised
    message_encoding: str  # 'cdr' for ROS 2
    schema_encoding: str = ''  # 'ros2msg', 'ros2idl' or '' (no definition in the bag)
    schema_text: str = field(default='', repr=False)


@lru_cache(maxsize=1)
def _builtin() -> Typestore:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class ChannelDecoder:
    """Decodes one channel's CDR payloads; the first candidate that works on a message is kept."""

    def __init__(self, msgtype: str, candidates: list[tuple[str, Typestore]]) -> None:
        self.msgtype = msgtype
        self._candidates = candidates
        self._chosen: Typestore | None = None

    def decode(self, raw: bytes) -> object:
        """The message object; raises BagReadError with a one-line reason when no candidate decodes it."""
        if self._chosen is not None:
            try:
                return self._chosen.deserialize_cdr(raw, self.msgtype)
            except Exception as exc:  # noqa: BLE001 - rosbags raises several types for bad data
                raise BagReadError(one_line(exc)) from None
        failures = []
        for label, store in self._candidates:
            try:
                message = store.deserialize_cdr(raw, self.msgtype)
            except Exception as exc:  # noqa: BLE001
                failures.append(f'{label} definition: {one_line(exc)}')
                continue
            self._chosen = store
            return message
        raise BagReadError('; '.join(failures))


class TypeResolver:
    """Per-bag decoders; definitions that agree share one typestore, conflicting ones get their own."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self._new_store = lambda: get_typestore(Stores.EMPTY)
        self._shared = self._new_store()
        self._by_definition: dict[tuple[str, str, str], Typestore | str] = {}

    def decoder(self, channel: ChannelInfo) -> ChannelDecoder | str:
        """A decoder for ``channel``, or a one-line reason why it has none."""
        candidates: list[tuple[str, Typestore]] = []
        embedded = self._embedded(channel)
        problem = ''
        if isinstance(embedded, str):
            problem = embedded
        elif embedded is not None:
            candidates.append(('bag', embedded))
        if channel.msgtype in _builtin().fielddefs:
            candidates.append(('ROS 2 Jazzy', _builtin()))
        if not candidates:
            why = f' ({problem})' if problem else ''
            return (f'type {channel.msgtype} has no usable definition in the bag{why} '
                    f'and is not a standard ROS 2 Jazzy type')
        return ChannelDecoder(channel.msgtype, candidates)

    def _embedded(self, channel: ChannelInfo) -> Typestore | str | None:
        if channel.schema_encoding not in ('ros2msg', 'ros2idl'):
            return None
        if channel.schema_encoding == 'ros2idl' and not channel.schema_text.strip():
            return None  # an empty ros2msg text is a valid definition (a message without fields)
        key = (channel.msgtype, channel.schema_encoding, channel.schema_text)
        if key not in self._by_definition:
            self._by_definition[key] = self._register(channel)
        return self._by_definition[key]

    def _register(self, channel: ChannelInfo) -> Typestore | str:
        from rosbags.typesys import get_types_from_idl, get_types_from_msg

        try:
            if channel.schema_encoding == 'ros2msg':
                types = get_types_from_msg(channel.schema_text, channel.msgtype)
            else:
                types = {}
                text = channel.schema_text
                parts = text.split(_IDL_SEPARATOR)[1:] if text.startswith(f'{_IDL_SEPARATOR}IDL: ') else [text]
                for part in parts:
                    types.update(get_types_from_idl(part.split('\n', 1)[1] if part.startswith('IDL: ') else part))
        except Exception as exc:  # noqa: BLE001 - the parser raises its own error types
            return f'its {channel.schema_encoding} definition does not parse: {one_line(exc)}'
        if channel.msgtype not in types:
            return f'its {channel.schema_encoding} definition does not define {channel.msgtype}'
        store = self._shared
        known = store.fielddefs
        if any(name in known and known[name] != value for name, value in types.items()):
            store = self._new_store()  # disagrees with a definition seen earlier in this bag
            known = store.fielddefs
        new = {name: value for name, value in types.items() if name not in known}
        try:
            store.register(new)
        except Exception as exc:  # noqa: BLE001
            return f'its {channel.schema_encoding} definition cannot be registered: {one_line(exc)}'
        return store
