"""CLEAR MOT, IDF1 and HOTA against py-motmetrics / TrackEval reference values on real files."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.eval.hota import SimilarityFrame, combine, hota
from rugslam.eval.mot import (
    ClearMot,
    FrameDistances,
    Identity,
    MotInputError,
    box_frames,
    clear_mot,
    euclidean_distance,
    identity,
    iou_distance,
    paper_metrics,
    read_mot_challenge,
)

# ../shared/data/README.md (py-motmetrics, IoU distance, threshold 0.5; HOTA from TrackEval)
REFERENCE = {
    "TUD-Campus": dict(mota=0.526462, motp=0.277201, fp=13, fn=150, idsw=7, idf1=0.557659, hota=0.391397),
    "TUD-Stadtmitte": dict(mota=0.564014, motp=0.345904, fp=45, fn=452, idsw=7, idf1=0.644619, hota=0.397849),
    "combined": dict(mota=0.555116, motp=0.330177, fp=58, fn=602, idsw=14, idf1=0.624296, hota=0.399957),
}


def _evaluate(root, name):
    frames = box_frames(
        read_mot_challenge(root / name / "gt.txt"), read_mot_challenge(root / name / "test.txt")
    )
    dist = [FrameDistances(g, h, iou_distance(iou, 0.5)) for g, h, iou in frames]
    sim = [SimilarityFrame(g, h, iou) for g, h, iou in frames]
    return clear_mot(dist), identity(dist), hota(sim)


@pytest.fixture(scope="module")
def results(shared_data):
    root = shared_data / "mot_reference"
    return {name: _evaluate(root, name) for name in ("TUD-Campus", "TUD-Stadtmitte")}


def _check(clear: ClearMot, ident: Identity, hota_value: float, ref: dict) -> None:
    assert clear.mota == pytest.approx(ref["mota"], abs=1e-6)
    assert clear.motp == pytest.approx(ref["motp"], abs=1e-6)
    assert (clear.fp, clear.fn, clear.idsw) == (ref["fp"], ref["fn"], ref["idsw"])
    assert ident.idf1 == pytest.approx(ref["idf1"], abs=1e-6)
    assert hota_value == pytest.approx(ref["hota"], abs=1e-6)


@pytest.mark.parametrize("name", ["TUD-Campus", "TUD-Stadtmitte"])
def test_sequence_matches_reference(results, name):
    clear, ident, h = results[name]
    _check(clear, ident, h.hota, REFERENCE[name])


def test_combined_matches_reference(results):
    parts = list(results.values())
    clear = parts[0][0] + parts[1][0]
    ident = parts[0][1] + parts[1][1]
    _check(clear, ident, combine([p[2] for p in parts]).hota, REFERENCE["combined"])


def _frames(seq):
    """Frames from a list of (gt ids, hyp ids) with every same-position pair at distance 0.1."""
    out = []
    for gt, hyp in seq:
        dist = np.full((len(gt), len(hyp)), np.nan)
        for i, g in enumerate(gt):
            for j, h in enumerate(hyp):
                if g == h % 100:  # hypothesis 1xx covers object xx
                    dist[i, j] = 0.1
        out.append(FrameDistances(np.array(gt, np.int64), np.array(hyp, np.int64), dist))
    return out


def test_switch_and_fragmentation_counts():
    # object 1 tracked by 101, lost, then picked up by 201: one switch and one fragmentation
    seq = [([1], [101]), ([1], [101]), ([1], []), ([1], [201]), ([1], [201])]
    c = clear_mot(_frames(seq))
    assert (c.matches, c.fn, c.fp, c.idsw, c.frag) == (4, 1, 0, 1, 1)
    assert c.mota == pytest.approx(1 - 2 / 5)
    ident = identity(_frames(seq))
    assert ident.idtp == 2 and ident.idf1 == pytest.approx(2 * 2 / 9)


def test_previous_match_is_kept_over_a_cheaper_one():
    # frame 2: hypothesis 102 is nearer to object 1, but 101 is still valid, so no switch
    f1 = FrameDistances(np.array([1]), np.array([101]), np.array([[0.2]]))
    f2 = FrameDistances(np.array([1]), np.array([101, 102]), np.array([[0.4, 0.0]]))
    c = clear_mot([f1, f2])
    assert (c.idsw, c.fp) == (0, 1)
    assert c.motp == pytest.approx(0.3)


def test_paper_metrics_distance_and_class():
    gt_xyz = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    hyp_xyz = np.array([[0.3, 0.0, 0.0], [10.0, 0.4, 0.0], [20.0, 0.0, 0.0]])
    frame = FrameDistances(
        np.array([1, 2]),
        np.array([7, 8, 9]),
        euclidean_distance(gt_xyz, hyp_xyz, 0.5),
        gt_classes=np.array([30, 20]),
        hyp_classes=np.array([30, 30, 20]),
    )
    m = paper_metrics([frame])
    assert (m.matches, m.fp, m.fn) == (2, 1, 0)
    assert m.motp == pytest.approx(0.35)  # metres
    assert m.oca == pytest.approx(0.5)
    assert m.mota == pytest.approx(0.5)


def test_hota_of_a_perfect_tracker_is_one():
    frames = [SimilarityFrame(np.array([1, 2]), np.array([5, 6]), np.eye(2)) for _ in range(4)]
    assert hota(frames).hota == pytest.approx(1.0)
    # swap identities halfway: detection stays perfect, association halves
    swapped = frames[:2] + [SimilarityFrame(np.array([1, 2]), np.array([6, 5]), np.eye(2)) for _ in range(2)]
    h = hota(swapped)
    assert h.deta == pytest.approx(1.0) and h.assa == pytest.approx(1 / 3)


def test_bad_mot_file_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1,2,3\n")
    with pytest.raises(MotInputError, match="columns"):
        read_mot_challenge(bad)
    with pytest.raises(MotInputError, match="not found"):
        read_mot_challenge(tmp_path / "missing.txt")
