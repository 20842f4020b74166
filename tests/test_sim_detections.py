"""The simulated detector: exact without noise, rates and noise as configured, seeded; the truth reader."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.config import SimDetectorConfig
from rugslam.geometry import transform_boxes
from rugslam.objects.detection.sim_detections import SimDetector, lidar_detect_probability, perfect
from rugslam.objects.detection.sim_truth import SimCamera, SimObjects, SimTruth, SimTruthError, read_objects
from rugslam.sim.groundtruth import OBJECTS_HEADER, ObjectRow
from rugslam.types import SemanticClass

N_FRAMES = 1000
POINTS = np.array([0, 3, 10, 30, 2000])  # one actor per column, hit by these many lidar points
VISIBLE = np.array([True, True, False, True, True])
CLASSES = np.array([30, 20, 30, 30, 20])


def _pose(k: int) -> np.ndarray:
    """A lidar pose that turns, moves and tilts (the robot on rough ground)."""
    yaw, pitch = 0.01 * k, 0.2 * np.sin(0.03 * k)
    cz, sz, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    T = np.eye(4)
    T[:3, :3] = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array(
        [[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]
    )
    T[:3, 3] = [0.1 * k, 0.05 * k, 1.0]
    return T


@pytest.fixture(scope="module")
def truth() -> SimTruth:
    rng = np.random.default_rng(0)
    n = len(POINTS)
    frame = np.repeat(np.arange(N_FRAMES), n)
    boxes = np.column_stack(
        [rng.uniform(-20, 20, (len(frame), 2)), rng.uniform(0, 1, len(frame)),
         rng.uniform(-np.pi, np.pi, len(frame)), np.tile([[0.35, 0.6, 1.75]], (len(frame), 1))]
    )  # fmt: skip
    lo = rng.uniform(50, 300, (len(frame), 2))
    box2d = np.column_stack([lo, lo + rng.uniform(20, 100, (len(frame), 2))])
    visible = np.tile(VISIBLE, N_FRAMES)
    box2d[~visible] = np.nan
    objects = SimObjects(
        1_000 + frame * 100_000_000, frame, np.tile(np.arange(1, n + 1), N_FRAMES),
        np.tile(CLASSES, N_FRAMES), boxes, np.tile(POINTS, N_FRAMES), visible, box2d,
    )  # fmt: skip
    K = np.array([[380.0, 0, 319.5], [0, 380.0, 239.5], [0, 0, 1]])
    camera = SimCamera(K, 640, 480, np.eye(4))
    return SimTruth(
        objects, np.unique(objects.stamp_ns), np.array([_pose(k) for k in range(N_FRAMES)]), camera
    )


def _lidar(frames):
    return [d for f in frames for d in f.lidar], np.concatenate([f.lidar_source for f in frames])


def _image(frames):
    return [d for f in frames for d in f.image], np.concatenate([f.image_source for f in frames])


def test_zero_noise_reproduces_the_truth_exactly(truth):
    frames = SimDetector(perfect()).detect(truth)
    o = truth.objects
    for f in frames[:50]:
        rows = np.flatnonzero(o.frame == f.frame)
        seen = rows[o.lidar_points[rows] > 0]
        assert f.lidar_source.tolist() == o.ids[seen].tolist()  # one box per actor hit, none else
        fd = f.frame_detections()
        back = transform_boxes(fd.boxes, f.T_map_lidar)  # lidar frame -> map
        expected = o.boxes[seen]
        assert np.allclose(back[:, :3], expected[:, :3], atol=1e-9)
        assert np.allclose(np.cos(back[:, 3] - expected[:, 3]), 1.0, atol=1e-12)
        assert np.array_equal(back[:, 4:], expected[:, 4:]) and np.array_equal(fd.classes, o.classes[seen])
        shown = rows[o.visible[rows]]
        assert f.image_source.tolist() == o.ids[shown].tolist()
        assert np.array_equal(fd.image_boxes, o.box2d[shown])


def test_lidar_misses_follow_the_points_and_image_misses_the_rate(truth):
    cfg = perfect().model_copy(
        update={"lidar_miss_rate": 0.2, "lidar_miss_points": 10.0, "image_miss_rate": 0.3}
    )
    frames = SimDetector(cfg).detect(truth)
    _, lidar_src = _lidar(frames)
    _, image_src = _image(frames)
    for actor, n in enumerate(POINTS, start=1):
        p = lidar_detect_probability(np.array([n]), 0.2, 10.0)[0]
        hits = np.count_nonzero(lidar_src == actor)
        assert abs(hits - p * N_FRAMES) <= 4.5 * np.sqrt(N_FRAMES * p * (1 - p)) + 1e-9, (n, hits, p)
        shown = np.count_nonzero(image_src == actor)
        if VISIBLE[actor - 1]:
            assert abs(shown - 0.7 * N_FRAMES) <= 4.5 * np.sqrt(N_FRAMES * 0.21)
        else:
            assert shown == 0  # not visible: never an image detection
    assert np.count_nonzero(lidar_src == 1) == 0  # no lidar point: never a lidar detection


def test_false_positives_are_poisson_and_in_range(truth):
    cfg = perfect().model_copy(update={"lidar_false_positives": 0.8, "image_false_positives": 1.5})
    frames = SimDetector(cfg).detect(truth)
    lidar, lsrc = _lidar(frames)
    image, isrc = _image(frames)
    for src, mean in ((lsrc, 0.8), (isrc, 1.5)):
        count = np.count_nonzero(src == 0)
        assert abs(count - mean * N_FRAMES) <= 4.5 * np.sqrt(mean * N_FRAMES)
    fp_xy = np.array([d.box.center[:2] for d, s in zip(lidar, lsrc, strict=True) if s == 0])
    assert np.linalg.norm(fp_xy, axis=1).max() <= cfg.lidar_false_positive_range_m
    fp_2d = np.array([d.box2d for d, s in zip(image, isrc, strict=True) if s == 0])
    assert fp_2d.min() >= 0 and fp_2d[:, 2].max() <= 639 and fp_2d[:, 3].max() <= 479
    assert np.all(fp_2d[:, 2] >= fp_2d[:, 0]) and np.all(fp_2d[:, 3] >= fp_2d[:, 1])


def test_noise_and_class_confusion_match_the_configuration(truth):
    cfg = perfect().model_copy(
        update={"lidar_position_std_m": 0.2, "lidar_yaw_std_rad": 0.05, "lidar_class_confusion": 0.1,
                "image_box_std_px": 4.0, "image_class_confusion": 0.25}
    )  # fmt: skip
    frames = SimDetector(cfg).detect(truth)
    clean = SimDetector(perfect()).detect(truth)  # same actors detected: no misses configured
    res, dyaw, img_res, lidar_wrong, image_wrong, n_l, n_i = [], [], [], 0, 0, 0, 0
    for f, c in zip(frames, clean, strict=True):
        a, b = f.frame_detections(), c.frame_detections()
        res.append(a.boxes[:, :3] - b.boxes[:, :3])
        dyaw.append(np.angle(np.exp(1j * (a.boxes[:, 3] - b.boxes[:, 3]))))
        inside = (
            (b.image_boxes[:, [0, 1]] > 15).all(1) & (b.image_boxes[:, 2] < 624) & (b.image_boxes[:, 3] < 464)
        )
        img_res.append((a.image_boxes - b.image_boxes)[inside])  # away from the border: no clipping
        lidar_wrong += np.count_nonzero(a.classes != b.classes)
        image_wrong += sum(d.class_id != e.class_id for d, e in zip(f.image, c.image, strict=True))
        n_l, n_i = n_l + len(a.classes), n_i + len(f.image)
    res, dyaw, img_res = np.vstack(res), np.concatenate(dyaw), np.vstack(img_res)
    # sample std of n Gaussian values: relative error ~ 1 / sqrt(2n); 5 sigma bounds
    for values, std in ((res, 0.2), (dyaw, 0.05), (img_res, 4.0)):
        assert values.std() == pytest.approx(std, rel=5 / np.sqrt(2 * values.size))
        assert abs(values.mean()) < 5 * std / np.sqrt(values.size)
    for wrong, n, rate in ((lidar_wrong, n_l, 0.1), (image_wrong, n_i, 0.25)):
        assert abs(wrong - rate * n) <= 4.5 * np.sqrt(n * rate * (1 - rate))


def test_seeded_and_sensors_independent(truth):
    cfg = SimDetectorConfig(seed=4)
    o = truth.objects
    short = SimTruth(o.select(o.frame < 200), truth.stamps_ns[:200], truth.T_map_lidar[:200], truth.camera)
    a = SimDetector(cfg).detect(short)
    b = SimDetector(cfg).detect(short)
    c = SimDetector(cfg.model_copy(update={"image_miss_rate": 0.5})).detect(short)
    d = SimDetector(cfg.model_copy(update={"seed": 5})).detect(short)

    def boxes(frames):
        return np.vstack([f.frame_detections().boxes for f in frames])

    assert np.array_equal(boxes(a), boxes(b))
    assert np.array_equal(boxes(a), boxes(c))  # the image's parameters leave the lidar's detections alone
    assert len(_image(a)[0]) != len(_image(c)[0])
    assert boxes(a).shape != boxes(d).shape or not np.array_equal(boxes(a), boxes(d))


def test_read_objects_round_trips_the_simulators_rows_and_rejects_bad_files(tmp_path):
    rows = [
        ObjectRow(5, 0, 1, SemanticClass.PERSON, np.array([1.0, 2.0, 0.5]), np.array([0.35, 0.6, 1.75]), 0.3,
                  42, True, np.array([10.0, 20.0, 30.5, 60.25])),
        ObjectRow(5, 0, 2, SemanticClass.TROLLEY, np.array([-4.0, 1.0, 0.2]), np.array([1.2, 0.7, 1.0]), -2.0,
                  0, False, None),
    ]  # fmt: skip
    path = tmp_path / "objects.csv"
    path.write_text("\n".join([OBJECTS_HEADER] + [r.format() for r in rows]) + "\n")
    o = read_objects(path)
    assert o.ids.tolist() == [1, 2] and o.classes.tolist() == [30, 20] and o.lidar_points.tolist() == [42, 0]
    assert np.allclose(o.boxes[0], [1.0, 2.0, 0.5, 0.3, 0.35, 0.6, 1.75])
    assert np.allclose(o.box2d[0], [10.0, 20.0, 30.5, 60.25]) and np.isnan(o.box2d[1]).all()
    assert o.visible.tolist() == [True, False]
    path.write_text("stamp_ns,frame\n1,2\n")
    with pytest.raises(SimTruthError, match="header"):
        read_objects(path)
    path.write_text(OBJECTS_HEADER + "\n" + rows[0].format().replace("person", "dragon") + "\n")
    with pytest.raises(SimTruthError, match="dragon"):
        read_objects(path)
    with pytest.raises(SimTruthError, match="not found"):
        read_objects(tmp_path / "missing.csv")
