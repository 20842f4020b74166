"""A finished run, to query: poses at any time, the tracked objects, their futures, the maps.

What :meth:`rugslam.pipeline.Pipeline.results` returns (and :func:`rugslam.pipeline.run_map`
carries), or :meth:`Results.load` reads back from a run's output folder. Times are int64 ns,
poses 4x4 ``T_map_lidar``, positions metres in ``map`` (DESIGN.md). Queries at a time ``t``
answer for the sweep whose start is nearest ``t`` (:meth:`Results.sweep_at`):

- :meth:`Results.pose_at` the pose at ``t`` itself (interpolated);
- :meth:`Results.objects_at` the confirmed tracks of that sweep (:class:`~rugslam.types.TrackedObject`);
- :meth:`Results.track` one track's whole history, :meth:`Results.future` its prediction made
  at that sweep (:class:`~rugslam.types.TrackFuture`);
- :meth:`Results.static_map` / :meth:`Results.raw_map` the maps, :meth:`Results.is_dynamic`
  one sweep's labels (per point, bag order).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rugslam.errors import RugslamError
from rugslam.geometry import interpolate_pose
from rugslam.types import (
    NS_PER_S,
    OTHER_CLASS_ID,
    Futures,
    SemanticClass,
    TrackedObject,
    TrackFuture,
    TrackReport,
    Trajectory,
)

if TYPE_CHECKING:
    from rugslam.slam.odometry import Odometry, SweepResult

#: What a run folder must hold for :meth:`Results.load` (a subset of rugslam.outputs.RUN_FILES;
#: a test keeps them in step). A folder with poses but without these is an older rugslam's run.
LOADED_FILES = (
    "summary.json",
    "poses_tum.txt",
    "timing.csv",
    "tracks.csv",
    "futures.csv",
    "static_map.pcd",
    "raw_map.pcd",
    "labels/",
)
#: The summary.json keys this version reads (an older summary lacks some).
SUMMARY_KEYS = ("rugslam_version", "sweeps", "stage_ms", "config_sha256")
#: The tracks.csv / futures.csv headers this version reads (rugslam.outputs writes them).
TRACKS_HEADER = "stamp_ns,track_id,class,state,x,y,z,length,width,height,yaw,vx,vy,vz,score"
FUTURES_HEADER = "stamp_ns,track_id,horizon_s,x,y,z"


class ResultsError(RugslamError):
    """A folder that is not a run's output, or a query outside the run."""


@dataclass
class FutureTable:
    """Every prediction of a run as arrays, sorted by (stamp, track): row i is the future of
    track ``track_ids[i]`` made at the sweep ``stamps_ns[i]``, point k at ``offsets_ns[k]`` after it."""

    stamps_ns: np.ndarray  # (N,) int64
    track_ids: np.ndarray  # (N,) int64
    offsets_ns: np.ndarray  # (F,) int64, horizons after the present
    positions: np.ndarray  # (N, F, 3) m in map

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    def find(self, stamp_ns: int, track_id: int) -> int | None:
        """Row of the future of ``track_id`` made at ``stamp_ns``, None where there is none."""
        lo = int(np.searchsorted(self.stamps_ns, stamp_ns, side="left"))
        hi = int(np.searchsorted(self.stamps_ns, stamp_ns, side="right"))
        hit = np.flatnonzero(self.track_ids[lo:hi] == track_id)
        return lo + int(hit[0]) if len(hit) else None

    @staticmethod
    def from_futures(futures: list[Futures]) -> FutureTable:
        """From the per-sweep Futures records a run keeps in memory."""
        rows = [f for f in futures if f.stamp_ns is not None and len(f.track_ids)]
        if not rows:
            return FutureTable(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64),
                               np.zeros((0, 0, 3)))  # fmt: skip
        steps = rows[0].selected.shape[1]
        offsets = rows[0].step_ns * np.arange(1, steps + 1, dtype=np.int64)
        stamps = np.concatenate([np.full(len(f.track_ids), int(f.stamp_ns), np.int64) for f in rows])
        ids = np.concatenate([np.asarray(f.track_ids, np.int64) for f in rows])
        pos = np.concatenate([np.asarray(f.selected[:, :steps, :3], float) for f in rows])
        order = np.lexsort((ids, stamps))
        return FutureTable(stamps[order], ids[order], offsets, pos[order])


@dataclass
class Results:
    """The outcome of a run; :meth:`pose_at` answers at any stamp the run covers."""

    trajectory: Trajectory  # T_map_lidar at every sweep start (final, loop-corrected)
    keyframes: Trajectory  # T_map_lidar of the graph's keyframes
    sweeps: list[SweepResult] = field(default_factory=list)  # per sweep, as processed
    loop_closures: int = 0
    raw_map_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (M, 3) m, map
    static_map_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # dynamic removed
    raw_map_intensity: np.ndarray | None = None  # (M,) mean intensity per voxel
    static_map_intensity: np.ndarray | None = None
    tracks: list[TrackReport] = field(default_factory=list)  # per sweep, confirmed tracks in map
    futures: list[Futures] = field(default_factory=list)  # per sweep with tracks, their futures in map
    summary: dict = field(default_factory=dict)  # summary.json, when read back
    output_dir: Path | None = None  # the run's folder: is_dynamic reads its labels/ from there
    labels: dict[int, np.ndarray] = field(default_factory=dict)  # sweep index -> labels kept in memory
    _odometry: Odometry | None = field(default=None, repr=False)  # IMU-rate poses while in memory
    _future_table: FutureTable | None = field(default=None, repr=False)  # built on first use
    _period_ns: int | None = field(default=None, repr=False)  # median sweep period, on first use

    def __len__(self) -> int:
        return len(self.trajectory)

    @property
    def failed_registrations(self) -> int:
        """Sweeps after the first whose registration failed (the IMU prediction carried them)."""
        return sum(1 for s in self.sweeps[1:] if not s.registered)

    @property
    def recovered_registrations(self) -> int:
        """Sweeps whose first registration failed and another starting guess passed."""
        return sum(1 for s in self.sweeps if s.recovered)

    @property
    def degenerate_registrations(self) -> int:
        """Sweeps whose registration left a translation direction barely constrained."""
        return sum(1 for s in self.sweeps if s.degenerate)

    def raw_map(self) -> np.ndarray:
        """(M, 3) m: every registered point in ``map``, one centroid per export voxel."""
        return self.raw_map_points

    def static_map(self) -> np.ndarray:
        """(M, 3) m: the clean map, dynamic points removed, one centroid per export voxel."""
        return self.static_map_points

    def pose_at(self, stamp_ns: int) -> np.ndarray:
        """4x4 T_map_lidar at ``stamp_ns``: the IMU-rate motion inside a sweep when the run is in
        memory, else interpolated between sweep starts (Slerp / linear)."""
        if self._odometry is not None:
            return self._odometry.pose_at(int(stamp_ns))
        stamps = self.trajectory.stamps_ns
        if len(stamps) == 0 or not stamps[0] <= stamp_ns <= stamps[-1]:
            span = f"[{stamps[0]}, {stamps[-1]}] ns" if len(stamps) else "nothing"
            raise ResultsError(f"no pose at {stamp_ns} ns: the run covers {span}")
        k = min(int(np.searchsorted(stamps, stamp_ns, side="right")) - 1, len(stamps) - 2)
        if k < 0:  # a single sweep
            return self.trajectory.poses[0].copy()
        alpha = (stamp_ns - stamps[k]) / (stamps[k + 1] - stamps[k])
        return interpolate_pose(self.trajectory.poses[k], self.trajectory.poses[k + 1], float(alpha))

    # -------------------------------------------------------------------------------------
    # objects

    def sweep_at(self, stamp_ns: int) -> int:
        """Index of the sweep whose start is nearest ``stamp_ns``; a stamp more than one sweep
        period before the first or after the last is outside the run (ResultsError)."""
        stamps = self.trajectory.stamps_ns
        if len(stamps) == 0:
            raise ResultsError("the run has no sweeps")
        t = int(stamp_ns)
        if self._period_ns is None:  # once: queries in a loop over an hour's sweeps stay cheap
            self._period_ns = int(np.median(np.diff(stamps))) if len(stamps) > 1 else 0
        period = self._period_ns
        if not stamps[0] - period <= t <= stamps[-1] + period:
            span = f"[{stamps[0]}, {stamps[-1]}] ns"
            raise ResultsError(f"no sweep near {t} ns: the run's sweeps start in {span}")
        k = int(np.searchsorted(stamps, t))
        if k == len(stamps) or (k > 0 and t - stamps[k - 1] <= stamps[k] - t):
            k -= 1
        return k

    def _report(self, index: int) -> TrackReport | None:
        """The track report of sweep ``index`` (None when the run tracked no objects there)."""
        stamp = int(self.trajectory.stamps_ns[index])
        if index < len(self.tracks) and self.tracks[index].stamp_ns == stamp:
            return self.tracks[index]  # one report per sweep, the usual case
        return next((r for r in self.tracks if r.stamp_ns == stamp), None)

    def objects_at(self, stamp_ns: int) -> list[TrackedObject]:
        """The confirmed tracks at the sweep nearest ``stamp_ns``: boxes (x y z at the centre, m;
        yaw, rad; length, width, height, m), ids, classes, velocities (m/s), in ``map``.
        Empty where nothing was tracked (or the run had ``--no-objects``)."""
        report = self._report(self.sweep_at(stamp_ns))
        return report.records() if report is not None else []

    def track_ids(self) -> np.ndarray:
        """(T,) int64, sorted: every confirmed track of the run."""
        ids = [r.ids for r in self.tracks]
        return np.unique(np.concatenate([np.zeros(0, np.int64), *ids]).astype(np.int64))

    def track(self, track_id: int) -> list[TrackedObject]:
        """Track ``track_id`` at every sweep that reported it, in time order."""
        tid = int(track_id)
        out = [o for r in self.tracks if np.any(r.ids == tid) for o in r.records() if o.track_id == tid]
        if not out:
            raise ResultsError(f"no track {track_id} in this run ({_ids_text(self.track_ids())})")
        return out

    def future(self, track_id: int, stamp_ns: int) -> TrackFuture:
        """The predicted positions of ``track_id`` made at the sweep nearest ``stamp_ns``."""
        index = self.sweep_at(stamp_ns)
        sweep_ns = int(self.trajectory.stamps_ns[index])
        table = self.future_table()
        row = table.find(sweep_ns, int(track_id))
        if row is None:
            if track_id not in self.track_ids():
                raise ResultsError(f"no track {track_id} in this run ({_ids_text(self.track_ids())})")
            raise ResultsError(f"track {track_id} has no prediction at sweep {index} ({sweep_ns} ns)")
        return TrackFuture(sweep_ns, int(track_id), sweep_ns + table.offsets_ns, table.positions[row].copy())

    def future_table(self) -> FutureTable:
        """Every prediction of the run as arrays (futures.csv read on first use, when loaded)."""
        if self._future_table is None:
            if self.output_dir is not None and not self.futures:
                self._future_table = read_futures(self.output_dir / "futures.csv")
            else:
                self._future_table = FutureTable.from_futures(self.futures)
        return self._future_table

    # -------------------------------------------------------------------------------------
    # labels

    def is_dynamic(self, sweep_index: int) -> np.ndarray:
        """(N,) bool per point of sweep ``sweep_index`` (0-based, bag order), in the bag's point
        order: True where the point was removed as moving (label 251), False where kept or
        unused (9, 0)."""
        from rugslam.io.labels import MOVING, label_path, read_labels

        index = int(sweep_index)
        if not 0 <= index < len(self.trajectory):
            raise ResultsError(f"sweep {index} is not in this run (sweeps 0..{len(self.trajectory) - 1})")
        if index in self.labels:
            return np.asarray(self.labels[index]) == MOVING
        if self.output_dir is None:
            raise ResultsError("these results keep no labels: read a run's folder with Results.load(OUT)")
        path = label_path(self.output_dir / "labels", index)
        if not path.is_file():
            raise ResultsError(f"{path}: missing (the run was interrupted before this sweep's labels?)")
        return read_labels(path) == MOVING

    # -------------------------------------------------------------------------------------
    # reading a run back

    @staticmethod
    def load(output: str | Path) -> Results:
        """The results a `rugslam map` run wrote into ``output``: poses, tracks, maps; futures and
        labels are read when first asked for. A folder that is not a run of this version is one
        ResultsError line."""
        from rugslam.io.poses import read_tum
        from rugslam.mapping.export import read_pcd

        out = check_run_dir(output)
        summary = _read_summary(out / "summary.json")
        trajectory = _guard(out / "poses_tum.txt", read_tum)
        if summary["sweeps"] != len(trajectory):
            raise ResultsError(
                f"{out}: summary.json counts {summary['sweeps']} sweeps, poses_tum.txt has {len(trajectory)}"
            )
        empty = Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)))
        return Results(
            trajectory,
            empty,
            loop_closures=int(summary.get("loop_closures", 0)),
            raw_map_points=_guard(out / "raw_map.pcd", read_pcd),
            static_map_points=_guard(out / "static_map.pcd", read_pcd),
            tracks=read_tracks(out / "tracks.csv", trajectory.stamps_ns),
            summary=summary,
            output_dir=out,
        )


def check_run_dir(output: str | Path) -> Path:
    """``output`` as a Path if it holds a whole run of this rugslam version, else one line saying
    what it is instead (missing, a file, not a run, an older run)."""
    out = Path(output)
    if not out.exists():
        raise ResultsError(f"{out}: no such folder")
    if not out.is_dir():
        raise ResultsError(f"{out}: not a folder (Results.load reads a `rugslam map -o OUT` folder)")
    if not (out / "summary.json").is_file() and not (out / "poses_tum.txt").is_file():
        raise ResultsError(f"{out}: not a rugslam map output (no summary.json, no poses_tum.txt)")
    from rugslam.io.output_set import read_manifest

    missing = [name for name in LOADED_FILES if not (out / name.rstrip("/")).exists()]
    if missing and read_manifest(out) is None:
        # a run writes into OUT as it goes and its manifest last: none means it did not finish
        raise ResultsError(
            f"{out}: an unfinished run, killed or still running (no {', '.join(missing)}, no manifest): "
            "map the bag again"
        )
    if missing:
        raise ResultsError(
            f"{out}: a run from an older rugslam (no {', '.join(missing)}): map the bag again with this one"
        )
    return out


def _read_summary(path: Path) -> dict:
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ResultsError(f"{path}: not readable JSON ({type(exc).__name__})") from None
    if not isinstance(summary, dict):
        raise ResultsError(f"{path}: not a run summary (a JSON object expected)")
    missing = [k for k in SUMMARY_KEYS if k not in summary]
    if missing:
        raise ResultsError(
            f"{path}: a summary from an older rugslam (no {', '.join(missing)}): map the bag again"
        )
    if not isinstance(summary["sweeps"], int):
        raise ResultsError(f"{path}: 'sweeps' is not a count")
    return summary


def _guard(path: Path, read):
    """``read(path)`` with any reader's error as one ResultsError line naming the file."""
    try:
        return read(path)
    except RugslamError as exc:
        raise ResultsError(str(exc)) from None
    except (OSError, ValueError, IndexError, RuntimeError) as exc:
        raise ResultsError(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None


def _class_id(name: str) -> int:
    """Class id of a tracks.csv class name: SemanticClass's, OTHER_CLASS_ID for 'other' (and for
    any name it lacks: whatever it is, it is an object that moved)."""
    try:
        return int(SemanticClass[name.upper()])
    except KeyError:
        return OTHER_CLASS_ID


def read_tracks(path: str | Path, sweep_stamps_ns: np.ndarray) -> list[TrackReport]:
    """tracks.csv as one TrackReport per sweep of ``sweep_stamps_ns`` (empty where no row)."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: not readable ({type(exc).__name__})") from None
    if not rows or ",".join(rows[0]) != TRACKS_HEADER:
        raise ResultsError(f"{path}: expected the header {TRACKS_HEADER}")
    rows = [r for r in rows[1:] if r]
    try:
        stamps = np.array([int(r[0]) for r in rows], np.int64)
        ids = np.array([int(r[1]) for r in rows], np.int64)
        classes = np.array([_class_id(r[2]) for r in rows], np.int64)
        coasting = np.array([r[3] == "coasting" for r in rows], bool)
        num = np.array([[float(v) for v in r[4:15]] for r in rows], float).reshape(-1, 11)
    except (ValueError, IndexError) as exc:
        raise ResultsError(f"{path}: malformed row ({exc})") from None
    if len(stamps) and not np.isin(stamps, sweep_stamps_ns).all():
        bad = int(stamps[~np.isin(stamps, sweep_stamps_ns)][0])
        raise ResultsError(f"{path}: a row at {bad} ns, which is no sweep of poses_tum.txt")
    boxes = np.column_stack([num[:, 0:3], num[:, 6], num[:, 3:6]])  # x y z yaw l w h
    order = np.argsort(stamps, kind="stable")
    stamps, ids, classes, boxes, num = stamps[order], ids[order], classes[order], boxes[order], num[order]
    coasting = coasting[order]
    bounds = np.searchsorted(stamps, sweep_stamps_ns, side="left"), np.searchsorted(
        stamps, sweep_stamps_ns, side="right"
    )
    out = []
    for stamp, lo, hi in zip(sweep_stamps_ns.tolist(), *bounds, strict=True):
        out.append(
            TrackReport(
                int(stamp), ids[lo:hi], boxes[lo:hi], num[lo:hi, 7:10], num[lo:hi, 10], classes[lo:hi],
                np.full((hi - lo, 4), np.nan),  # tracks.csv keeps no image boxes
                coasting[lo:hi],
            )
        )  # fmt: skip
    return out


def read_futures(path: str | Path) -> FutureTable:
    """futures.csv as a FutureTable (every prediction must cover the same horizons)."""
    path = Path(path)
    try:
        with path.open(encoding="utf-8") as f:
            header = f.readline().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: not readable ({type(exc).__name__})") from None
    if header != FUTURES_HEADER:
        raise ResultsError(f"{path}: expected the header {FUTURES_HEADER}")
    try:
        # stamps stay integers: float64 cannot hold epoch nanoseconds exactly
        keys = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(0, 1), dtype=np.int64, ndmin=2)
        values = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(2, 3, 4, 5), dtype=float, ndmin=2)
    except ValueError as exc:
        raise ResultsError(f"{path}: malformed row ({exc})") from None
    if len(keys) == 0:
        return FutureTable.from_futures([])
    offsets_ns = np.unique(np.round(values[:, 0] * NS_PER_S).astype(np.int64))
    steps = len(offsets_ns)
    if len(keys) % steps:
        raise ResultsError(f"{path}: {len(keys)} rows are not whole predictions of {steps} horizons")
    order = np.lexsort((values[:, 0], keys[:, 1], keys[:, 0]))
    keys, values = keys[order].reshape(-1, steps, 2), values[order].reshape(-1, steps, 4)
    same = (keys == keys[:, :1]).all() and np.allclose(np.round(values[:, :, 0] * NS_PER_S), offsets_ns)
    if not same:
        raise ResultsError(f"{path}: predictions with differing horizons (each needs all {steps})")
    return FutureTable(keys[:, 0, 0].copy(), keys[:, 0, 1].copy(), offsets_ns, values[:, :, 1:4].copy())


def _ids_text(ids: np.ndarray) -> str:
    if len(ids) == 0:
        return "it tracked no objects"
    shown = ", ".join(str(i) for i in ids[:12].tolist())
    return f"its tracks: {shown}" + (f" and {len(ids) - 12} more" if len(ids) > 12 else "")
