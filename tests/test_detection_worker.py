"""The detection process: the deskewed points and clusters of the main process, a clear error when gone."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import tiny_scenario

from rugslam.cli import main
from rugslam.config import DetectionConfig
from rugslam.objects.detection.lidar import LidarDetector
from rugslam.objects.detection.sim_sweeps import iter_labelled_sweeps
from rugslam.objects.detection.worker import ClusterWorker, DetectionProcessError
from rugslam.sim.record import record
from rugslam.slam.deskew import SweepMotion
from rugslam.slam.odometry import deskewed
from rugslam.threads import single_threaded_blas


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("det_worker") / "sim"
    record(tiny_scenario(seed=3, duration_s=1.0, camera=False), out, progress=False)
    return out


def test_the_process_gives_the_clusters_of_the_main_process(recording):
    detector = LidarDetector(DetectionConfig())
    worker = ClusterWorker(detector, process=True)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.02, 0.0]  # 0.1 m over the sweep: the points move by up to that
    motion = SweepMotion.constant_velocity(T, 0.1)
    try:
        for k, sweep in enumerate(list(iter_labelled_sweeps(recording))[:3]):
            times = np.linspace(0.0, 0.1, len(sweep.xyz))
            worker.submit(sweep.xyz, times, motion if k else None)  # the first one as it is
            points, there = worker.collect()
            with single_threaded_blas():  # as the process and rugslam map run it
                expected = deskewed(sweep.xyz, times, motion if k else None)
                here = detector.detect_clusters(expected)
            np.testing.assert_array_equal(points, expected)
            assert (k == 0) == np.array_equal(points, sweep.xyz)
            assert len(here) > 0
            for name in ("boxes", "probs", "counts", "labels"):
                np.testing.assert_array_equal(getattr(there, name), getattr(here, name))
            assert worker.cpu_ms > 0
    finally:
        worker.close()
    worker.close()  # twice is fine


def test_a_dead_process_is_one_clear_error(recording):
    sweep = next(iter(iter_labelled_sweeps(recording)))
    worker = ClusterWorker(LidarDetector(DetectionConfig()), process=True)
    worker._worker.process.kill()
    worker._worker.process.join()
    with pytest.raises(DetectionProcessError, match="detection process"):
        worker.submit(sweep.xyz, np.zeros(len(sweep.xyz)), None)
        worker.collect()
    worker.close()


def test_rugslam_map_gives_the_same_outputs_with_and_without_the_process(recording, tmp_path):
    off = tmp_path / "off.yaml"
    off.write_text("detection:\n  process: false\n")
    outputs = {}
    for name, extra in (("process", []), ("inline", ["--config", str(off)])):
        out = tmp_path / name
        assert main(["map", str(recording / "bag"), "-o", str(out), "-q", "--no-report", *extra]) == 0
        outputs[name] = out
    for name in ("poses_tum.txt", "tracks.csv", "futures.csv", "static_map.pcd", "raw_map.pcd"):
        assert (outputs["process"] / name).read_bytes() == (outputs["inline"] / name).read_bytes(), name
    header = (outputs["process"] / "timing.csv").read_text().splitlines()[0].split(",")
    rows = np.loadtxt(outputs["process"] / "timing.csv", delimiter=",", skiprows=1, ndmin=2)
    assert rows[:, header.index("clustering_cpu_ms")].sum() > 0  # the process's own time, reported
