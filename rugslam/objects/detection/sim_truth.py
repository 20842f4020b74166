"""The simulator's object ground truth as arrays: objects.csv, the lidar poses and the camera.

A recording's OUT/ground_truth/ holds objects.csv (every actor at every sweep stamp: its box in
``map``, the lidar points that hit it, whether the image taken at that stamp shows it and its
2D box there), lidar_poses_tum.txt (T_map_lidar at each sweep stamp) and scenario.yaml (the
effective scenario, from which the camera's intrinsics and its pose on the lidar come).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.objects.tracking.projection import Projector
from rugslam.types import SemanticClass

OBJECTS_HEADER = (
    "stamp_ns,frame,id,class,x,y,z,length,width,height,yaw,lidar_points,visible_camera,"
    "u_min,v_min,u_max,v_max"
)


class SimTruthError(RugslamError):
    """A simulator ground-truth folder is missing a file or has a malformed one."""


@dataclass
class SimObjects:
    """The rows of objects.csv: one per actor per sweep stamp; boxes in ``map``."""

    stamp_ns: np.ndarray  # (N,) int64
    frame: np.ndarray  # (N,) int64 sweep index
    ids: np.ndarray  # (N,) int64 actor (instance) id
    classes: np.ndarray  # (N,) int64 SemanticClass
    boxes: np.ndarray  # (N, 7) x, y, z, yaw, length, width, height (m, rad)
    lidar_points: np.ndarray  # (N,) int64 points of that sweep on the actor
    visible: np.ndarray  # (N,) bool: the image at that stamp shows it
    box2d: np.ndarray  # (N, 4) u_min, v_min, u_max, v_max (px), NaN when not visible

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def select(self, mask: np.ndarray) -> SimObjects:
        return SimObjects(*(getattr(self, f)[mask] for f in self.__dataclass_fields__))


@dataclass
class SimCamera:
    """A pinhole camera rigidly mounted on the lidar."""

    K: np.ndarray  # (3, 3) px
    width: int  # px
    height: int  # px
    T_lidar_camera: np.ndarray  # (4, 4), camera optical frame in the lidar frame

    def projector(self) -> Projector:
        """Pixels (N, 2) of lidar-frame points (N, 3), with the in-front mask (z > 0.1 m)."""
        T_camera_lidar = np.linalg.inv(self.T_lidar_camera)

        def project(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            p = np.asarray(xyz, float).reshape(-1, 3) @ T_camera_lidar[:3, :3].T + T_camera_lidar[:3, 3]
            front = p[:, 2] > 0.1
            z = np.where(front, p[:, 2], 1.0)  # behind the camera: any finite pixel, masked out
            uv = (p @ self.K.T)[:, :2] / z[:, None]
            return uv, front

        return project


@dataclass
class SimTruth:
    """One recording's ground truth: objects, sweep stamps with T_map_lidar, the camera (or None)."""

    objects: SimObjects
    stamps_ns: np.ndarray  # (F,) int64 sweep stamps
    T_map_lidar: np.ndarray  # (F, 4, 4)
    camera: SimCamera | None

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])


def _class_id(name: str, path: Path) -> int:
    try:
        return int(SemanticClass[name.upper()])
    except KeyError:
        raise SimTruthError(f"{path}: unknown class {name!r}") from None


def read_objects(path: str | Path) -> SimObjects:
    """objects.csv as arrays (a missing file, another header or a bad value is a SimTruthError)."""
    path = Path(path)
    if not path.is_file():
        raise SimTruthError(f"objects file not found: {path}")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or ",".join(rows[0]) != OBJECTS_HEADER:
        raise SimTruthError(f"{path}: expected the header {OBJECTS_HEADER}")
    rows = [r for r in rows[1:] if r]
    try:
        ints = np.array([[int(r[0]), int(r[1]), int(r[2]), int(r[11]), int(r[12])] for r in rows], np.int64)
        floats = np.array([[float(v) for v in r[4:11]] for r in rows], float)
        box2d = np.array([[float(v) if v else np.nan for v in r[13:17]] for r in rows], float)
    except (ValueError, IndexError) as exc:
        raise SimTruthError(f"{path}: malformed row ({exc})") from None
    ints, floats, box2d = ints.reshape(-1, 5), floats.reshape(-1, 7), box2d.reshape(-1, 4)
    boxes = np.column_stack([floats[:, :3], floats[:, 6], floats[:, 3:6]])  # x y z yaw l w h
    return SimObjects(
        ints[:, 0], ints[:, 1], ints[:, 2], np.array([_class_id(r[3], path) for r in rows], np.int64),
        boxes, ints[:, 3], ints[:, 4].astype(bool), box2d,
    )  # fmt: skip


def read_camera(scenario_path: Path, T_base_lidar: np.ndarray | None = None) -> SimCamera | None:
    """The camera of a recording's scenario.yaml; None when the scenario records no images."""
    from rugslam.sim.rig import Rig
    from rugslam.sim.scenario import load_scenario

    rig_spec = load_scenario(scenario_path).sensors
    if not rig_spec.camera.enabled:
        return None
    rig = Rig.from_spec(rig_spec)
    c = rig_spec.camera
    K = np.array([[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]])
    T_base_lidar = rig.T_base_lidar if T_base_lidar is None else T_base_lidar
    return SimCamera(K, c.width, c.height, np.linalg.inv(T_base_lidar) @ rig.T_base_camera)


def read_truth(ground_truth_dir: str | Path) -> SimTruth:
    """Read OUT/ground_truth (objects.csv, lidar_poses_tum.txt, scenario.yaml)."""
    from rugslam.io.poses import read_tum

    gt = Path(ground_truth_dir)
    if not gt.is_dir():
        raise SimTruthError(f"ground-truth folder not found: {gt}")
    objects = read_objects(gt / "objects.csv")
    poses_path = gt / "lidar_poses_tum.txt"
    if not poses_path.is_file():
        raise SimTruthError(f"lidar poses not found: {poses_path}")
    traj = read_tum(poses_path)
    # objects.csv carries the exact integer stamps; the TUM file's float seconds round them
    stamps = np.unique(objects.stamp_ns)
    if len(stamps) and len(stamps) != len(traj):
        raise SimTruthError(f"{gt}: {len(stamps)} object stamps but {len(traj)} lidar poses")
    if len(stamps) and np.abs(stamps - traj.stamps_ns).max() > 1_000_000:
        raise SimTruthError(f"{gt}: object stamps and lidar pose stamps differ by more than 1 ms")
    scenario = gt / "scenario.yaml"
    camera = read_camera(scenario) if scenario.is_file() else None
    return SimTruth(objects, stamps if len(stamps) else traj.stamps_ns, traj.poses, camera)
