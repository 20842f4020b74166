"""The lidar detector on a tiny simulated bag: shipped weights, a person, `rugslam detect`, bad weights."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from sim_helpers import tiny_scenario

from rugslam.cli import main
from rugslam.config import DetectionConfig
from rugslam.geometry import transform_boxes
from rugslam.io.weights import save_weights
from rugslam.objects.detection.classifier import (
    CLASS_NAMES,
    DEFAULT_WEIGHTS,
    SHIPPED_WEIGHTS,
    ClassifierWeightsError,
    build_network,
    build_point_network,
    load_classifier,
    meta_path,
)
from rugslam.objects.detection.clusters import N_FEATURES
from rugslam.objects.detection.detect_bag import CSV_HEADER
from rugslam.objects.detection.lidar import OTHER_CLASS_ID, LidarDetector, SweepClusters, other_detections
from rugslam.objects.detection.sim_sweeps import iter_labelled_sweeps
from rugslam.objects.detection.sim_truth import read_truth
from rugslam.sim.record import record
from rugslam.types import SemanticClass


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("det") / "sim"
    record(tiny_scenario(seed=3, duration_s=0.3, camera=False), out, progress=False)
    return out


@pytest.fixture(scope="module")
def detector():
    return LidarDetector(DetectionConfig())


def test_shipped_weights_load():
    clf = load_classifier()
    assert clf.class_names == CLASS_NAMES
    assert DEFAULT_WEIGHTS.stat().st_size < 300_000  # small enough to ship
    assert set(clf.size_prior) == {"person", "trolley"}
    probs = clf.predict_proba(np.zeros((2, len(clf.mean))))
    assert probs.shape == (2, 3) and np.allclose(probs.sum(axis=1), 1.0)


def test_shipped_point_set_weights_load():
    clf = load_classifier(SHIPPED_WEIGHTS["pointnet"])
    assert clf.needs_points and clf.n_points >= 8 and 0.0 <= clf.min_score <= 1.0
    assert SHIPPED_WEIGHTS["pointnet"].stat().st_size < 300_000
    det = LidarDetector(DetectionConfig(classifier="pointnet"))
    assert det.classifier.needs_points


def test_a_simulated_person_is_detected_as_a_person(recording, detector):
    truth = read_truth(recording / "ground_truth")
    as_person, near = 0, []
    for sweep in iter_labelled_sweeps(recording):
        found = detector.detect_clusters(sweep.xyz)
        # the cluster holding most of the followed pedestrian's (actor 1, about 5 m ahead) points
        on_person = (sweep.instance == 1) & (found.labels >= 0)
        assert on_person.sum() > 50
        cluster = np.bincount(found.labels[on_person]).argmax()
        as_person += int(np.argmax(found.probs[cluster]) == CLASS_NAMES.index("person"))
        # detect() reports it as a PERSON box near the true box (lidar frame)
        objects = truth.objects.select((truth.objects.frame == sweep.index) & (truth.objects.ids == 1))
        true_box = transform_boxes(objects.boxes, np.linalg.inv(truth.T_map_lidar[sweep.index]))[0]
        people = [d for d in detector.detect(sweep.xyz, sweep.stamp_ns) if d.class_id == SemanticClass.PERSON]
        assert all(0.5 <= d.score <= 1.0 and d.stamp_ns == sweep.stamp_ns for d in people)
        near.append(min((np.hypot(*(d.box.center[:2] - true_box[:2])) for d in people), default=np.inf))
    # single-sweep classification is not perfect (see the benchmark): most of the sweeps, not all
    assert as_person >= 2, as_person
    assert sum(d < 0.3 for d in near) >= 2, near


def test_rugslam_detect_writes_the_csv(recording, tmp_path, capsys):
    out = tmp_path / "det"
    assert main(["detect", str(recording / "bag"), "-o", str(out), "-q"]) == 0
    text = (out / "detections_lidar.csv").read_text()
    assert text.splitlines()[0] == CSV_HEADER == "stamp_ns,frame,class,score,x,y,z,length,width,height,yaw"
    rows = list(csv.DictReader(text.splitlines()))
    assert rows, "the followed pedestrian at least"
    assert {r["class"] for r in rows} <= {"person", "trolley", "other"}
    assert {int(r["frame"]) for r in rows} <= {0, 1, 2}
    assert all(0.0 <= float(r["score"]) <= 1.0 for r in rows)
    assert "detected" in capsys.readouterr().out


def test_rugslam_detect_bad_bag_is_one_line(tmp_path, capsys):
    assert main(["detect", str(tmp_path / "missing"), "-o", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rugslam: error:") and "\n" not in err


def _corrupt_weights(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"this is not a torch file")
    meta_path(bad).write_text(meta_path(DEFAULT_WEIGHTS).read_text())
    return bad


def test_corrupt_or_missing_weights_are_one_clear_error(tmp_path):
    with pytest.raises(ClassifierWeightsError, match="not a readable weights file"):
        load_classifier(_corrupt_weights(tmp_path))
    with pytest.raises(ClassifierWeightsError, match="not found"):
        load_classifier(tmp_path / "nothing.pt")
    meta = tmp_path / "m.pt"
    meta.write_bytes(DEFAULT_WEIGHTS.read_bytes())
    meta_path(meta).write_text("{not json")
    with pytest.raises(ClassifierWeightsError, match="malformed"):
        load_classifier(meta)


def test_rugslam_detect_with_corrupt_weights_exits_2_before_reading(recording, tmp_path, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"detection:\n  weights: {_corrupt_weights(tmp_path)}\n")
    rc = main(["detect", str(recording / "bag"), "-o", str(tmp_path / "o"), "--config", str(cfg), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "weights" in err
    assert not (tmp_path / "o" / "detections_lidar.csv").exists()


def _point_weights(tmp_path, net, kind="pointnet", **extra):
    meta = json.loads(meta_path(DEFAULT_WEIGHTS).read_text())
    meta.update(kind=kind, n_points=8, mean=[0.0] * N_FEATURES, std=[1.0] * N_FEATURES, **extra)
    path = tmp_path / f"{kind}.pt"
    save_weights(net, meta, path)
    return path


def test_point_set_classifier_in_numpy_matches_its_torch_network(tmp_path):
    import torch

    torch.manual_seed(0)
    net = build_point_network(N_FEATURES)
    clf = load_classifier(_point_weights(tmp_path, net))
    assert clf.needs_points and clf.n_points == 8
    rng = np.random.default_rng(0)
    feats, pts = rng.normal(size=(5, N_FEATURES)), rng.normal(size=(5, 8, 3)).astype(np.float32)
    with torch.no_grad():
        want = torch.softmax(net(torch.tensor(feats, dtype=torch.float32), torch.tensor(pts)), 1).numpy()
    got = clf.predict_proba(feats, pts)
    assert np.allclose(got, want, atol=1e-5)
    # a max over the points: the same points twice over (a small cluster's repeats) change nothing
    assert np.allclose(clf.predict_proba(feats, np.concatenate([pts, pts], axis=1)), got, atol=1e-6)
    with pytest.raises(ValueError, match="points"):
        clf.predict_proba(feats)
    # the operating score: the weights' own unless the config names one; out of 0..1 is refused
    assert clf.min_score == 0.5 and load_classifier(DEFAULT_WEIGHTS).min_score == 0.5
    tuned = _point_weights(tmp_path, net, min_score=0.8)
    assert LidarDetector(DetectionConfig(weights=str(tuned))).min_score == 0.8
    assert LidarDetector(DetectionConfig(weights=str(tuned), min_score=0.6)).min_score == 0.6
    with pytest.raises(ClassifierWeightsError, match="min_score"):
        load_classifier(_point_weights(tmp_path, net, min_score=1.5))
    # the JSON says pointnet but the tensors are a features-only MLP: one clear error
    with pytest.raises(ClassifierWeightsError, match="tensor shapes|unexpected tensors"):
        load_classifier(_point_weights(tmp_path, build_network(N_FEATURES)))


def test_other_detections_only_for_unknown_movers():
    boxes = np.array(
        [[5.0, 0, 0.5, 0, 1.0, 0.5, 1.0], [8.0, 0, 0.9, 0, 0.6, 0.35, 1.7], [9.0, 1, 0.5, 0, 1, 1, 1]]
    )
    probs = np.array([[0.1, 0.1, 0.8], [0.9, 0.05, 0.05], [0.2, 0.1, 0.7]])
    found = SweepClusters(boxes, probs, np.array([40, 40, 3]), np.zeros(0, np.int64))
    out = other_detections(7, found, np.array([True, True, True]), min_points=10)
    assert [d.class_id for d in out] == [OTHER_CLASS_ID]  # the person is not repeated, 3 points too few
    assert out[0].box.center[0] == 5.0 and 0.5 <= out[0].score <= 1.0 and out[0].stamp_ns == 7
    assert other_detections(7, found, np.zeros(3, bool)) == []


def test_rugslam_detect_with_poses_uses_the_scene_memory(recording, tmp_path, capsys):
    poses = recording / "ground_truth" / "lidar_poses_tum.txt"
    out = tmp_path / "ctx"
    assert main(["detect", str(recording / "bag"), "-o", str(out), "--poses", str(poses), "-q"]) == 0
    assert (out / "detections_lidar.csv").read_text().splitlines()[0] == CSV_HEADER
    # poses of other stamps (shifted by 1 s): one line naming the file, no CSV
    shifted = tmp_path / "shifted.txt"
    rows = [line.split() for line in poses.read_text().splitlines() if line and not line.startswith("#")]
    shifted.write_text("".join(" ".join([f"{float(r[0]) + 1.0:.9f}", *r[1:]]) + "\n" for r in rows))
    capsys.readouterr()
    rc = main(["detect", str(recording / "bag"), "-o", str(tmp_path / "o"), "--poses", str(shifted), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "shifted.txt" in err and "no pose within" in err
    assert not (tmp_path / "o" / "detections_lidar.csv").exists()
