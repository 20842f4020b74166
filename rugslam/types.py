"""Plain records that every stage shares.

Conventions (see DESIGN.md): time is int64 nanoseconds; poses are 4x4 float64 numpy arrays
named ``T_<parent>_<child>`` (child expressed in parent); SI units; frames after REP-103/105.
Records hold numpy arrays and plain values only: no gtsam, open3d or ROS types cross a module
boundary.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

NS_PER_S = 1_000_000_000


def ns_to_s(stamp_ns: int | np.ndarray) -> float | np.ndarray:
    """Nanoseconds (int64) to float seconds; arrays stay arrays."""
    if isinstance(stamp_ns, np.ndarray):
        return stamp_ns.astype(np.int64) / NS_PER_S
    return int(stamp_ns) / NS_PER_S


def s_to_ns(stamp_s: float | np.ndarray) -> int | np.ndarray:
    """Float seconds to int64 nanoseconds, rounded to the nearest nanosecond."""
    if isinstance(stamp_s, np.ndarray):
        return np.round(stamp_s * NS_PER_S).astype(np.int64)
    return int(round(float(stamp_s) * NS_PER_S))


class SemanticClass(IntEnum):
    """Point and object classes, using SemanticKITTI's ids where one exists.

    A ``.label`` value is ``class_id | (instance_id << 16)``; instance 0 means static.
    """

    UNLABELED = 0
    PERSON = 30  # pedestrians (actors)
    TROLLEY = 20  # SemanticKITTI "other-vehicle": hand carts and trolleys (actors)
    VEGETATION = 70  # canopies and bushes
    TRUNK = 71
    TERRAIN = 72
    OTHER_OBJECT = 99  # rocks


#: Classes of things that move (the tracker's classes).
DYNAMIC_CLASSES = (SemanticClass.PERSON, SemanticClass.TROLLEY)

#: Class id of a class-agnostic mover ("other"): an object the classifier does not know that
#: moved (the scene's memory) or an image class mapped to "other". SemanticClass has no such
#: member (its ids follow SemanticKITTI); 1 is unused there (SemanticKITTI's "outlier"), so it
#: cannot be confused with a person (30) or trolley (20).
OTHER_CLASS_ID = 1


def class_name(class_id: int) -> str:
    """Lower-case name of a SemanticClass id, e.g. 30 -> 'person'; OTHER_CLASS_ID -> 'other'."""
    if class_id == OTHER_CLASS_ID:
        return "other"
    return SemanticClass(class_id).name.lower()


@dataclass
class Sweep:
    """One lidar sweep in the sensor frame.

    ``stamp_ns`` is the sweep start (header.stamp). ``time`` is each point's offset after it,
    in seconds (float32), or None when the sensor does not provide it.
    """

    stamp_ns: int
    xyz: np.ndarray  # (N, 3) float64, metres, in `frame_id`
    time: np.ndarray | None = None  # (N,) float32, seconds after stamp_ns
    intensity: np.ndarray | None = None  # (N,) float32
    ring: np.ndarray | None = None  # (N,) uint16, laser index
    frame_id: str = "lidar"

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


@dataclass
class ImuSamples:
    """A run of IMU samples in the IMU frame, time-ordered.

    ``linear_acceleration`` is specific force (includes the reaction to gravity: an IMU at
    rest with z up reads about +9.81 m/s^2 on z).
    """

    stamps_ns: np.ndarray  # (N,) int64
    angular_velocity: np.ndarray  # (N, 3) rad/s
    linear_acceleration: np.ndarray  # (N, 3) m/s^2
    frame_id: str = "imu"

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    @staticmethod
    def empty(frame_id: str = "imu") -> ImuSamples:
        return ImuSamples(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), frame_id)


@dataclass
class Image:
    """A camera image. ``data`` is (H, W) or (H, W, C) as the encoding implies."""

    stamp_ns: int
    data: np.ndarray
    encoding: str  # ROS encoding: mono8, rgb8, bgr8, 16UC1, 32FC1, ...
    frame_id: str = "camera"


@dataclass
class CameraInfo:
    """Pinhole intrinsics of a camera (optical frame: z forward, x right, y down)."""

    width: int
    height: int
    K: np.ndarray  # (3, 3) intrinsic matrix, pixels
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))  # distortion coefficients
    distortion_model: str = "plumb_bob"
    frame_id: str = "camera"

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix [K | 0]."""
        return np.hstack([self.K, np.zeros((3, 1))])


@dataclass
class StaticTransform:
    """A fixed transform: ``T`` is the pose of ``child`` in ``parent`` (T_parent_child)."""

    parent: str
    child: str
    T: np.ndarray  # (4, 4) float64


@dataclass
class Frame:
    """What the pipeline processes once per lidar sweep.

    The sweep, the IMU samples since the previous sweep's start up to the end of this one,
    and the camera image nearest to the sweep (if any).
    """

    sweep: Sweep
    imu: ImuSamples
    image: Image | None = None


@dataclass
class Trajectory:
    """Timestamped poses of one frame in another (e.g. T_map_lidar at each sweep)."""

    stamps_ns: np.ndarray  # (N,) int64
    poses: np.ndarray  # (N, 4, 4) float64

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])


@dataclass
class Box3D:
    """An oriented 3D box: centre, size and yaw about the frame's z axis."""

    center: np.ndarray  # (3,) metres
    size: np.ndarray  # (3,) length (along heading), width, height, metres
    yaw: float  # rad, heading about +z

    def as_row(self) -> np.ndarray:
        """(7,) ``x, y, z, yaw, l, w, h``: the row of a box array (rugslam.geometry)."""
        return np.r_[np.asarray(self.center, float)[:3], float(self.yaw), np.asarray(self.size, float)[:3]]

    @staticmethod
    def from_row(row: np.ndarray) -> Box3D:
        """The record of a box-array row ``x, y, z, yaw, l, w, h``."""
        row = np.asarray(row, float)
        return Box3D(center=row[:3].copy(), size=row[4:7].copy(), yaw=float(row[3]))


def box_rows(boxes: Sequence[Box3D]) -> np.ndarray:
    """(N, 7) box array from Box3D records."""
    return np.array([b.as_row() for b in boxes], float).reshape(-1, 7)


@dataclass
class Detection:
    """One detection in one frame: a 3D box (lidar) and/or a 2D box (image)."""

    stamp_ns: int
    class_id: int  # SemanticClass
    score: float
    box: Box3D | None = None  # in the sensor frame unless stated otherwise
    box2d: np.ndarray | None = None  # (4,) u_min, v_min, u_max, v_max, pixels


@dataclass
class Futures:
    """Predicted futures of tracks from one present instant, in the frame of their histories.

    Point k (0-based) of a future lies ``(k + 1) * step_ns`` after the present.
    """

    track_ids: np.ndarray  # (N,) int64
    step_ns: int  # time between future points
    selected: np.ndarray  # (N, F, D) metres: the prediction (MANTRA candidate nearest the Kalman filter)
    candidates: np.ndarray  # (N, K, F, D) metres, most similar memory first
    from_kf: np.ndarray  # (N,) bool: history too short for MANTRA, the Kalman filter predicted alone
    stamp_ns: int | None = None  # the present the futures start from, where known


@dataclass
class TrackedObject:
    """One tracked object at one frame, as a tracker reports it."""

    stamp_ns: int
    track_id: int
    class_id: int  # majority vote of the detections it was measured by
    score: float  # score of the detection that last measured it
    box: Box3D  # in the tracking frame (world when poses are given, else the sensor frame)
    velocity: np.ndarray  # (3,) m/s in the tracking frame
    box2d: np.ndarray | None = None  # (4,) u_min, v_min, u_max, v_max, pixels


@dataclass
class FrameDetections:
    """One frame's detections: lidar boxes and image boxes (image boxes may be absent).

    ``image_boxes`` None means the frame has no image (lidar-only frame); an empty (0, 4)
    array means an image in which nothing was detected.
    """

    stamp_ns: int
    boxes: np.ndarray  # (N, 7) x, y, z, yaw, l, w, h in the sensor frame (m, rad)
    scores: np.ndarray  # (N,)
    classes: np.ndarray  # (N,) int class ids
    image_boxes: np.ndarray | None = None  # (K, 4) u_min, v_min, u_max, v_max, px
    image_scores: np.ndarray | None = None  # (K,)
    # (N,) bool: low-score lidar detections, which may only measure tracks the first pass left
    # unmatched (a second pass) and start none; None = every detection is a first-pass one
    low: np.ndarray | None = None

    @staticmethod
    def from_detections(
        stamp_ns: int,
        lidar: Sequence[Detection],
        image: Sequence[Detection] | None,
        low: Sequence[Detection] = (),
    ) -> FrameDetections:
        """From Detection records (e.g. a simulated detector's): 3D ones from lidar, 2D from the image;
        ``low`` are low-score lidar detections for the tracker's second pass (after ``lidar``)."""
        with_box = [d for d in lidar if d.box is not None]
        low = [d for d in low if d.box is not None]
        frame = FrameDetections(
            stamp_ns,
            box_rows([d.box for d in with_box + low]),
            np.array([d.score for d in with_box + low], float),
            np.array([d.class_id for d in with_box + low], np.int64),
        )
        if low:
            frame.low = np.arange(len(with_box) + len(low)) >= len(with_box)
        if image is not None:
            with_2d = [d for d in image if d.box2d is not None]
            frame.image_boxes = np.array([d.box2d for d in with_2d], float).reshape(-1, 4)
            frame.image_scores = np.array([d.score for d in with_2d], float)
        return frame


@dataclass
class TrackReport:
    """Tracks reported in one frame."""

    stamp_ns: int
    ids: np.ndarray  # (M,) int64
    boxes: np.ndarray  # (M, 7) in the tracking frame
    velocities: np.ndarray  # (M, 3) m/s
    scores: np.ndarray  # (M,)
    classes: np.ndarray  # (M,)
    box2d: np.ndarray  # (M, 4) px, NaN where no image box
    # (M,) bool: confirmed tracks that no detection supported this frame (their state coasts);
    # None where the tracker reports measured tracks only
    coasting: np.ndarray | None = None

    def states(self) -> list[str]:
        """Per track, ``tracking`` (measured this frame) or ``coasting`` (predicted only)."""
        if self.coasting is None:
            return ["tracking"] * len(self.ids)
        return ["coasting" if c else "tracking" for c in self.coasting.tolist()]

    def measured(self) -> TrackReport:
        """The tracks a detection supported this frame (state ``tracking``): the tracker's output proper."""
        if self.coasting is None:
            return self
        keep = ~self.coasting
        return TrackReport(
            self.stamp_ns, self.ids[keep], self.boxes[keep], self.velocities[keep], self.scores[keep],
            self.classes[keep], self.box2d[keep],
        )  # fmt: skip

    def records(self) -> list[TrackedObject]:
        out = []
        for i in range(len(self.ids)):
            box2d = None if np.isnan(self.box2d[i]).any() else self.box2d[i].copy()
            b = self.boxes[i]
            box = Box3D.from_row(b)
            out.append(
                TrackedObject(
                    self.stamp_ns, int(self.ids[i]), int(self.classes[i]), float(self.scores[i]), box,
                    self.velocities[i].copy(), box2d,
                )
            )  # fmt: skip
        return out


@dataclass
class TrackFuture:
    """One track's predicted positions, made at one sweep (what :meth:`Results.future` answers)."""

    stamp_ns: int  # the sweep (the present) the prediction was made at
    track_id: int
    stamps_ns: np.ndarray  # (F,) int64, the instants predicted, after stamp_ns
    positions: np.ndarray  # (F, 3) m, box centres in ``map``
