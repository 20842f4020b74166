"""The files of a `rugslam map` run: streamed as the run goes, the rest written at its end.

Computation never writes; this module only writes. The run writes straight into the output
folder, a :class:`~rugslam.io.output_set.LiveSet`: the files that grow with the run are
streamed per sweep (:class:`RunWriter`), so a kill loses at most the sweep in progress, and
every file present in OUT is whole at every instant; the manifest ``.rugslam-set.json`` comes
last and marks a complete set:

- ``poses_tum.txt`` / ``poses_kitti.txt``: T_map_lidar at each sweep start (one line per sweep);
  streamed as estimated at each sweep, replaced at the end by the optimised trajectory;
- ``static_map.pcd`` / ``raw_map.pcd``: the clean map and the map with everything, one centroid
  (and mean intensity) per ``map_export_voxel_m`` voxel (written at the end);
- ``labels/NNNNNN.label``: per input sweep, per point in bag order, SemanticKITTI's
  moving-object convention: 9 static, 251 moving, 0 unused (each written whole when the mapper
  decides it, ``mapping.delay_sweeps`` sweeps behind);
- ``tracks.csv`` / ``futures.csv``: confirmed tracks per sweep, their predicted positions
  (streamed);
- ``config.yaml``: the effective configuration (written first);
- ``timing.csv``: per sweep, the milliseconds of each stage and whether registration succeeded,
  and the times beside the stages: the mapper's own, the detection process's (:data:`BESIDE_TIMES`)
  (streamed);
- ``summary.json``: the run in numbers (counts, failed / recovered registrations, per-stage ms,
  warnings such as implausible motion, tracks, removed points) and the config's hash (at the end).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np

from rugslam.config import DEFAULT_HEADER, Config, to_yaml, write_config
from rugslam.io.files import atomic_write_text
from rugslam.io.labels import MOVING, label_path, write_labels
from rugslam.io.output_set import LiveSet
from rugslam.io.poses import format_kitti, format_tum, write_kitti, write_tum
from rugslam.io.stream_file import StreamFile
from rugslam.mapping.export import write_pcd
from rugslam.results import Results
from rugslam.slam.odometry import STAGES as ODOMETRY_STAGES
from rugslam.slam.odometry import SweepResult
from rugslam.types import NS_PER_S, Futures, TrackReport, Trajectory, class_name

if TYPE_CHECKING:
    from rugslam.pipeline import FrameResult

#: The stages timed per sweep: the odometry's, then the pipeline's.
STAGES = (*ODOMETRY_STAGES, "detection", "tracking", "landmarks", "prediction", "clean")

#: The columns of futures.csv: each confirmed track's predicted positions, every step ahead.
FUTURE_COLUMNS = ("stamp_ns", "track_id", "horizon_s", "x", "y", "z")

#: The columns of tracks.csv: one row per confirmed track per sweep, in ``map``.
TRACK_COLUMNS = (
    "stamp_ns", "track_id", "class", "state", "x", "y", "z", "length", "width", "height", "yaw",
    "vx", "vy", "vz", "score",
)  # fmt: skip

#: The mapper's own time, reported beside the stages (not a stage of the sweep's path: with
#: ``mapping.thread`` it runs in a worker thread beside the next sweeps, so not in total_ms):
#: the wall and the CPU ms (the mapper thread's) of the mapper calls that ended since the
#: previous row. Inline (``mapping: {thread: false}``) that is this sweep's own call (the
#: ``clean`` stage less the hand-over); in the thread, the calls that ended while this sweep was
#: processed (the queue runs 1-2 sweeps behind). The column's mean is the mapper's time per
#: sweep; what ends after the last row (the queue, the held sweeps committed at the end) is
#: summary.json's ``mapper_end_ms``.
MAPPER_TIMES = ("mapper", "mapper_cpu")
#: Times beside the stages, not in total_ms: the mapper's, and the CPU ms the detection process
#: (detection.process) took to cluster the sweep while the main process registered it.
BESIDE_TIMES = (*MAPPER_TIMES, "clustering_cpu")

#: The columns of timing.csv, in order (the times beside the stages last, after total_ms).
TIMING_COLUMNS = (
    "index",
    "stamp_ns",
    "points",
    "source_points",
    "keyframe",
    "registered",
    "inlier_fraction",
    "aligned_fraction",
    "recovered",
    "degenerate",
    *(f"{stage}_ms" for stage in STAGES),
    "total_ms",
    *(f"{name}_ms" for name in BESIDE_TIMES),
)

#: The files every run writes.
RUN_FILES = (
    "poses_tum.txt",
    "poses_kitti.txt",
    "tracks.csv",
    "futures.csv",
    "static_map.pcd",
    "raw_map.pcd",
    "labels/",
    "config.yaml",
    "timing.csv",
    "summary.json",
)
#: The entries of RUN_FILES as names in the output folder.
RUN_FILES_ENTRIES = tuple(name.rstrip("/") for name in RUN_FILES)
#: The page about a run (rugslam.report), written after the set is complete, so not in the
#: manifest; the previous set's page still leaves and comes back with that set.
REPORT_NAME = "report.html"


def config_hash(cfg: Config) -> str:
    """sha256 of the effective config's YAML: two runs with the same hash ran the same settings."""
    return hashlib.sha256(to_yaml(cfg).encode()).hexdigest()


def write_run(folder: Path, results: Results, cfg: Config, summary: dict | None = None) -> None:
    """Write a whole run's files (but the labels) from ``results`` into ``folder`` at once (a
    run that streams uses :class:`RunWriter` instead)."""
    _write_final(Path(folder), results, cfg, summary or {})
    atomic_write_text(Path(folder) / "timing.csv", timing_csv(results.sweeps))
    atomic_write_text(Path(folder) / "tracks.csv", tracks_csv(results.tracks))
    atomic_write_text(Path(folder) / "futures.csv", futures_csv(results.futures))


def _write_final(folder: Path, results: Results, cfg: Config, summary: dict) -> None:
    """The files known only at the end: summary, optimised poses, maps, config."""
    summary = {**summary, "config_sha256": config_hash(cfg)}
    atomic_write_text(folder / "summary.json", json.dumps(summary, indent=2) + "\n")
    write_tum(folder / "poses_tum.txt", results.trajectory)
    write_kitti(folder / "poses_kitti.txt", results.trajectory)
    write_pcd(folder / "raw_map.pcd", results.raw_map(), results.raw_map_intensity)
    write_pcd(folder / "static_map.pcd", results.static_map(), results.static_map_intensity)
    write_config(cfg, folder / "config.yaml")


#: The files streamed per sweep, with their first line.
STREAMS = {
    "poses_tum.txt": "# timestamp tx ty tz qx qy qz qw\n",
    "poses_kitti.txt": "",
    "timing.csv": ",".join(TIMING_COLUMNS) + "\n",
    "tracks.csv": ",".join(TRACK_COLUMNS) + "\n",
    "futures.csv": ",".join(FUTURE_COLUMNS) + "\n",
}


class RunWriter:
    """A `rugslam map` run's files, written into ``out`` as the run goes.

    ::

        with RunWriter(out, cfg) as writer:     # previous set aside, config.yaml, empty streams
            for frame in frames:
                writer.add(pipeline.step(frame))  # the sweep's poses, timing, tracks, futures, labels
            writer.add_labels(pipeline.finish())
            writer.finish(pipeline.results(), summary)  # optimised poses, maps, summary; the set is whole

    Each :meth:`add` appends one whole block per streamed file; what OUT holds after a kill, a
    Ctrl-C or an error is said in :class:`~rugslam.io.output_set.LiveSet`.
    """

    def __init__(self, out: str | Path, cfg: Config, option: str = "-o") -> None:
        self.cfg = cfg
        self.live = LiveSet(out, (*RUN_FILES_ENTRIES, REPORT_NAME), option)
        self.streams: dict[str, StreamFile] = {}
        self.sweeps = 0
        self.removed_points = 0  # labels 251 written (points taken out of the clean map)
        self.track_ids: set[int] = set()  # confirmed tracks seen

    @property
    def path(self) -> Path:
        """The output folder (resolved)."""
        return self.live.real

    def __enter__(self) -> RunWriter:
        self.live.__enter__()
        try:
            spare = self.live.spare_dir
            (self.live / "labels").mkdir()
            self._put("config.yaml", to_yaml(self.cfg, DEFAULT_HEADER).encode())
            for name, header in STREAMS.items():
                self.streams[name] = StreamFile(self.live / name, spare, header.encode())
        except BaseException as exc:
            self._close_streams()
            self.live.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._close_streams()
        self.live.__exit__(exc_type, exc, tb)

    def _put(self, name: str, data: bytes) -> None:
        """Entry ``name`` of OUT written whole: into the run's folder, then renamed in."""
        part = self.live.spare_dir / f"{name}.part"
        part.write_bytes(data)
        os.rename(part, self.live / name)

    def _close_streams(self) -> None:
        for stream in self.streams.values():
            stream.close()
        self.streams = {}

    # -- per sweep ---------------------------------------------------------------------

    def add(self, result: FrameResult) -> None:
        """One processed sweep: its pose (as estimated now), timing row, tracks, futures and
        the labels the mapper decided at this step."""
        s = self.streams
        pose = Trajectory(np.array([result.stamp_ns], np.int64), result.T_map_lidar[None])
        s["poses_tum.txt"].append(format_tum(pose).split("\n", 1)[1].encode())
        s["poses_kitti.txt"].append(format_kitti(pose).encode())
        s["timing.csv"].append(_rows(timing_csv([result.odometry])))
        if result.tracks is not None:
            s["tracks.csv"].append(_rows(tracks_csv([result.tracks])))
            self.track_ids.update(int(i) for i in result.tracks.ids)
        if result.futures is not None:
            # what the run keeps of them (float32, stamped), so the file matches Results.futures
            f = result.futures
            selected = np.asarray(f.selected, np.float32)
            kept = dataclasses.replace(f, selected=selected, stamp_ns=result.stamp_ns)
            s["futures.csv"].append(_rows(futures_csv([kept])))
        self.add_labels(result.labels)
        self.sweeps += 1
        self.live.mark_streamed()

    def add_labels(self, labels: Iterable[tuple[int, np.ndarray]]) -> None:
        """Per-point labels of sweeps (index, (N,) uint32), each file written whole."""
        for index, values in labels:
            write_labels(label_path(self.live / "labels", index), values)
            self.removed_points += int(np.count_nonzero(values == MOVING))

    # -- the end -----------------------------------------------------------------------

    def finish(self, results: Results, summary: dict) -> list[str]:
        """The files known only at the end (the optimised poses replace the streamed ones), then
        the manifest: OUT holds a complete set. Returns its entries."""
        self._close_streams()
        stamps = results.trajectory.stamps_ns
        duration_s = float(stamps[-1] - stamps[0]) / NS_PER_S if len(stamps) > 1 else 0.0
        extra = {
            "duration_s": round(duration_s, 3),
            "tracks": len(self.track_ids),
            "removed_points": self.removed_points,
        }
        _write_final(self.live.real, results, self.cfg, {**summary, **extra})
        return self.live.commit()


def _rows(text: str) -> bytes:
    """A CSV text's rows without its header line."""
    return text.split("\n", 1)[1].encode()


def futures_csv(futures: Sequence[Futures]) -> str:
    """CSV text of FUTURE_COLUMNS, in ``map`` (m), horizons in s after the sweep's stamp."""
    rows = [",".join(FUTURE_COLUMNS)]
    for f in futures:
        step_s = f.step_ns / NS_PER_S
        for i, track_id in enumerate(f.track_ids.tolist()):
            for k, (x, y, z) in enumerate(f.selected[i, :, :3].tolist()):
                rows.append(f"{f.stamp_ns},{track_id},{(k + 1) * step_s:.2f},{x:.3f},{y:.3f},{z:.3f}")
    return "\n".join(rows) + "\n"


def tracks_csv(reports: Sequence[TrackReport]) -> str:
    """CSV text of TRACK_COLUMNS (boxes x y z yaw l w h in map; state: tracking or coasting)."""
    rows = [",".join(TRACK_COLUMNS)]
    for rep in reports:
        states = rep.states()
        for i in range(len(rep.ids)):
            x, y, z, yaw, length, width, height = rep.boxes[i]
            vx, vy, vz = rep.velocities[i]
            name = class_name_of(int(rep.classes[i]))
            rows.append(
                f"{rep.stamp_ns},{int(rep.ids[i])},{name},{states[i]},{x:.3f},{y:.3f},{z:.3f},{length:.3f},"
                f"{width:.3f},{height:.3f},{yaw:.4f},{vx:.3f},{vy:.3f},{vz:.3f},{float(rep.scores[i]):.3f}"
            )
    return "\n".join(rows) + "\n"


def class_name_of(class_id: int) -> str:
    """person, trolley, or other (a class id SemanticClass does not name)."""
    try:
        return class_name(class_id)
    except ValueError:
        return "other"


def timing_csv(sweeps: Sequence[SweepResult]) -> str:
    """CSV text, one row per sweep (see TIMING_COLUMNS)."""
    rows = [",".join(TIMING_COLUMNS)]
    for s in sweeps:
        t = s.timing_ms
        stages = ",".join(f"{t.get(stage, 0.0):.2f}" for stage in STAGES)
        total = sum(t.get(stage, 0.0) for stage in STAGES)
        beside = ",".join(f"{t.get(name, 0.0):.2f}" for name in BESIDE_TIMES)
        rows.append(
            f"{s.index},{s.stamp_ns},{s.num_points},{s.num_source},{int(s.keyframe)},{int(s.registered)},"
            f"{s.inlier_fraction:.3f},{s.aligned_fraction:.3f},{int(s.recovered)},{int(s.degenerate)},"
            f"{stages},{total:.2f},{beside}"
        )
    return "\n".join(rows) + "\n"
