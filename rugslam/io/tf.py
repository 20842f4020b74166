"""tf2 messages <-> :class:`rugslam.types.StaticTransform`, and a tree that composes them.

A ``geometry_msgs/TransformStamped`` with ``header.frame_id = parent`` and
``child_frame_id = child`` is the pose of the child in the parent: ``T_parent_child``, which
maps points from the child frame into the parent frame.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from rugslam.errors import BagError
from rugslam.io.messages import header, msg_class
from rugslam.types import StaticTransform


def matrix_from_msg(transform: Any) -> np.ndarray:
    """geometry_msgs/Transform (or Pose: position/orientation) -> 4x4 float64."""
    t = getattr(transform, "translation", None) or transform.position
    q = getattr(transform, "rotation", None) or transform.orientation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [t.x, t.y, t.z]
    return T


def quaternion_xyzw(T: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of the rotation part of a 4x4 pose."""
    return Rotation.from_matrix(np.asarray(T, np.float64)[:3, :3]).as_quat()


def transform_msg(T: np.ndarray) -> Any:
    """4x4 pose -> geometry_msgs/msg/Transform."""
    x, y, z, w = quaternion_xyzw(T)
    tx, ty, tz = (float(v) for v in np.asarray(T)[:3, 3])
    return msg_class("geometry_msgs/msg/Transform")(
        translation=msg_class("geometry_msgs/msg/Vector3")(x=tx, y=ty, z=tz),
        rotation=msg_class("geometry_msgs/msg/Quaternion")(x=float(x), y=float(y), z=float(z), w=float(w)),
    )


def tf_message(transforms: Iterable[StaticTransform], stamp_ns: int) -> Any:
    """A tf2_msgs/msg/TFMessage holding ``transforms``, all stamped ``stamp_ns``."""
    stamped = msg_class("geometry_msgs/msg/TransformStamped")
    return msg_class("tf2_msgs/msg/TFMessage")(
        transforms=[
            stamped(header=header(stamp_ns, t.parent), child_frame_id=t.child, transform=transform_msg(t.T))
            for t in transforms
        ]
    )


def transforms_from_msg(msg: Any) -> list[StaticTransform]:
    """The transforms of a TFMessage (/tf or /tf_static), leading '/' of frame names removed."""
    return [
        StaticTransform(
            parent=t.header.frame_id.lstrip("/"),
            child=t.child_frame_id.lstrip("/"),
            T=matrix_from_msg(t.transform),
        )
        for t in msg.transforms
    ]


class TransformTree:
    """The static frames of a robot; composes the transform between any two connected frames.

    Edges are kept both ways (the inverse on the way back), so ``lookup`` walks the tree
    from one frame to the other whatever the direction of each stored transform. A later
    transform for the same child replaces the earlier one, as tf2 does.
    """

    def __init__(self, transforms: Iterable[StaticTransform] = ()) -> None:
        self._edges: dict[str, dict[str, np.ndarray]] = {}
        self._parent_of: dict[str, str] = {}
        for t in transforms:
            self.add(t)

    def add(self, transform: StaticTransform) -> None:
        """Insert ``T_parent_child``, replacing any earlier transform of the same child."""
        old_parent = self._parent_of.get(transform.child)
        if old_parent is not None:
            del self._edges[old_parent][transform.child]
            del self._edges[transform.child][old_parent]
        T = np.asarray(transform.T, np.float64)
        self._edges.setdefault(transform.parent, {})[transform.child] = T
        self._edges.setdefault(transform.child, {})[transform.parent] = np.linalg.inv(T)
        self._parent_of[transform.child] = transform.parent

    @property
    def frames(self) -> list[str]:
        return sorted(self._edges)

    def transforms(self) -> list[StaticTransform]:
        """Every stored transform, as parent -> child, sorted by child."""
        return [
            StaticTransform(parent, child, self._edges[parent][child].copy())
            for child, parent in sorted(self._parent_of.items())
        ]

    def lookup(self, target: str, source: str) -> np.ndarray:
        """``T_target_source``: the pose of frame ``source`` in frame ``target`` (4x4)."""
        for frame in (target, source):
            if frame not in self._edges:
                raise BagError(
                    f"frame {frame!r} is not in the transform tree (frames: {', '.join(self.frames)})"
                )
        # Breadth-first from target; T[f] = T_target_f accumulates along the path.
        found = {target: np.eye(4)}
        queue = deque([target])
        while queue:
            frame = queue.popleft()
            if frame == source:
                return found[frame].copy()
            for neighbour, T_frame_neighbour in self._edges[frame].items():
                if neighbour not in found:
                    found[neighbour] = found[frame] @ T_frame_neighbour
                    queue.append(neighbour)
        raise BagError(f"no chain of transforms connects {target!r} and {source!r}")
