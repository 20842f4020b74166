"""The detection process: the deskewed points and clusters of the main process, a clear error when gone."""

from __future__ import annotations

from contextlib import closing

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


def _inputs(recording, count: int):
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.02, 0.0]
    motion = SweepMotion.constant_velocity(T, 0.1)
    sweeps = list(iter_labelled_sweeps(recording))[:count]
    return [(s.xyz, np.linspace(0.0, 0.1, len(s.xyz)), motion) for s in sweeps]


@pytest.mark.parametrize("how", ["shared memory", "pipe", "inline"])
def test_two_sweeps_in_flight_come_back_in_order_and_an_uncollected_one_is_dropped(
    recording, how, monkeypatch
):
    """rugslam map submits a sweep before collecting the previous one; a sweep whose step
    failed after submitting is never collected, and the next collect skips it. The points
    travel through shared memory, or through the pipe where a sweep is larger than a slot."""
    import rugslam.objects.detection.worker as worker_module

    if how == "pipe":
        monkeypatch.setattr(worker_module, "SLOT_POINTS", 1000)
    process = how != "inline"
    detector = LidarDetector(DetectionConfig())
    inputs = _inputs(recording, 4)
    with single_threaded_blas():
        expected = [detector.detect_clusters(deskewed(*sweep)) for sweep in inputs]
    worker = ClusterWorker(detector, process=process)
    # inline, collect clusters here: with one BLAS thread, as the process and rugslam map do
    with single_threaded_blas(), closing(worker):
        worker.submit(*inputs[0], token=1)
        worker.submit(*inputs[1], token=2)
        got = [worker.collect(1), worker.collect(2)]
        worker.submit(*inputs[2], token=3)  # its step fails: never collected
        worker.submit(*inputs[3], token=4)
        got.append(worker.collect(4))
        with pytest.raises(DetectionProcessError, match="no sweep was submitted"):
            worker.collect(5)
    assert all(len(sweep[0]) > 1000 for sweep in inputs)
    for (points, there), here, sweep in zip(got, [expected[0], expected[1], expected[3]],
                                            [inputs[0], inputs[1], inputs[3]], strict=True):  # fmt: skip
        np.testing.assert_array_equal(points, deskewed(*sweep))
        for name in ("boxes", "probs", "counts", "labels"):
            np.testing.assert_array_equal(getattr(there, name), getattr(here, name))


def test_stream_gives_what_step_gives(recording):
    """Pipeline.stream (a sweep's object stages after the next one registers) against step."""
    from rugslam.config import Config
    from rugslam.io.bag_reader import open_bag
    from rugslam.pipeline import Pipeline

    runs = {}
    for name in ("step", "stream"):
        with open_bag(recording / "bag") as bag:
            pipeline = Pipeline.from_bag(bag, Config())
            assert pipeline.clusters.in_process
            frames = pipeline.frames(bag)
            if name == "step":
                runs[name] = [pipeline.step(frame) for frame in frames]
            else:
                runs[name] = list(pipeline.stream(frames))
            runs[name].append(pipeline.finish())
            pipeline.close()
    *steps, step_tail = runs["step"]
    *streamed, stream_tail = runs["stream"]
    assert len(steps) == len(streamed) >= 8
    assert sum(len(r.tracks.ids) for r in steps) > 0  # something was tracked
    for a, b in zip(steps, streamed, strict=True):
        assert a.index == b.index
        np.testing.assert_array_equal(a.T_map_lidar, b.T_map_lidar)
        np.testing.assert_array_equal(a.detections.boxes, b.detections.boxes)
        np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
        np.testing.assert_array_equal(a.tracks.boxes, b.tracks.boxes)
        assert [i for i, _ in a.labels] == [i for i, _ in b.labels]
        for (_, la), (_, lb) in zip(a.labels, b.labels, strict=True):
            np.testing.assert_array_equal(la, lb)
    assert [i for i, _ in step_tail] == [i for i, _ in stream_tail]


def test_stream_still_gives_the_sweep_before_a_failed_one(recording):
    """A sweep whose registration raises ends the stream, but the sweep before it (registered,
    its object stages not yet run) still comes out first."""
    from rugslam.config import Config
    from rugslam.io.bag_reader import open_bag
    from rugslam.pipeline import Pipeline

    with open_bag(recording / "bag") as bag:
        pipeline = Pipeline.from_bag(bag, Config())
        register, calls = pipeline.odometry.register, []

        def fails_at_5(predicted):
            calls.append(1)
            if len(calls) == 6:
                raise RuntimeError("registration broke")
            return register(predicted)

        pipeline.odometry.register = fails_at_5
        got = []
        with pytest.raises(RuntimeError, match="registration broke"):
            for result in pipeline.stream(pipeline.frames(bag)):
                got.append(result.index)
        pipeline.close()
    assert got == [0, 1, 2, 3, 4]
