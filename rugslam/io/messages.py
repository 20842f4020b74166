"""ROS message objects: the type store we build them with, headers, stamps.

rugslam builds every outgoing message with the ROS 2 Humble type store of ``rosbags``
(plain dataclasses). ROS 1 spells a few types differently (``Header`` has ``seq``,
``CameraInfo`` has ``D K R P`` where ROS 2 has ``d k r p``); :func:`convert` rebuilds a
message for another store so the ROS 1 writer can serialise what the rest of the code built.
Readers get messages from whichever store the bag implies; :func:`field` reads a field under
either spelling.
"""

from __future__ import annotations

import dataclasses
from functools import cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from rugslam.errors import BagError

NS_PER_S = 1_000_000_000

#: Zero values for the base types a target store may have and the source lacks (ROS 1 ``seq``).
_ZERO = {"int": 0, "float": 0.0, "bool": False, "str": ""}


#: Standard types that rosbags' ROS 1 Noetic store lacks, with their ROS 1 definitions.
_ROS1_EXTRA = {"tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms"}


@cache
def typestore(store: Stores = Stores.ROS2_HUMBLE) -> Typestore:
    """The rosbags type store ``store`` (cached), completed with the types rugslam writes."""
    types = get_typestore(store)
    if store == Stores.ROS1_NOETIC:
        for name, definition in _ROS1_EXTRA.items():
            types.register(get_types_from_msg(definition, name))
    return types


def msg_class(msgtype: str, store: Stores = Stores.ROS2_HUMBLE) -> type:
    """The dataclass of ``msgtype`` (e.g. 'sensor_msgs/msg/Imu') in ``store``."""
    return typestore(store).types[msgtype]


def ns_to_time(stamp_ns: int) -> Any:
    """int64 ns -> builtin_interfaces/msg/Time; stamps before the epoch are rejected."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise BagError(f"negative timestamp {stamp_ns} ns cannot be stored in a ROS header")
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    return msg_class("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def time_to_ns(stamp: Any) -> int:
    """builtin_interfaces/msg/Time (ROS 1 or ROS 2) -> int64 ns."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def header(stamp_ns: int, frame_id: str) -> Any:
    """A std_msgs/msg/Header at ``stamp_ns`` in ``frame_id``."""
    return msg_class("std_msgs/msg/Header")(stamp=ns_to_time(stamp_ns), frame_id=frame_id)


def byte_array(data: Any) -> np.ndarray:
    """A message's ``uint8[]`` payload as a flat uint8 array (rosbags gives arrays; users may pass bytes)."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return np.frombuffer(data, np.uint8)
    return np.asarray(data, dtype=np.uint8).reshape(-1)


def field(msg: Any, name: str) -> Any:
    """``msg.name``, also found when the message's store spells it in upper case (ROS 1)."""
    try:
        return getattr(msg, name)
    except AttributeError:
        return getattr(msg, name.upper())


def convert(msg: Any, store: Stores) -> Any:
    """Rebuild ``msg`` (and its nested messages) as the classes of ``store``.

    Fields are matched by name, ignoring case; a field the target has and the source lacks
    gets its zero value. Arrays and scalars are shared, not copied.
    """
    cls = typestore(store).types[msg.__msgtype__]
    source = {f.name.lower(): getattr(msg, f.name) for f in dataclasses.fields(msg)}
    values = {}
    for f in dataclasses.fields(cls):
        if f.name == "__msgtype__":
            continue
        value = source.get(f.name.lower(), _ZERO.get(str(f.type)))
        if value is None:
            raise BagError(f"cannot convert {msg.__msgtype__}: no value for field {f.name!r}")
        values[f.name] = _convert_value(value, store)
    return cls(**values)


def _convert_value(value: Any, store: Stores) -> Any:
    if hasattr(value, "__msgtype__"):
        return convert(value, store)
    if isinstance(value, list) and value and hasattr(value[0], "__msgtype__"):
        return [convert(v, store) for v in value]
    return value
