"""The offline output of `rugslam track kitti`: a track's short gaps filled by interpolation."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.cli import main
from rugslam.objects.tracking.offline import fill_gaps
from rugslam.types import TrackReport


def _report(k: int, ids, x=0.0, yaw=0.0, left=0.0, score=1.0) -> TrackReport:
    n = len(ids)
    boxes = np.tile([x, 1.0, 0.0, yaw, 4.0, 2.0, 1.5], (n, 1))
    return TrackReport(
        k, np.asarray(ids, np.int64), boxes, np.zeros((n, 3)), np.full(n, score), np.full(n, 10),
        np.tile([left, 100.0, left + 50.0, 150.0], (n, 1)),
    )  # fmt: skip


def test_a_short_gap_is_filled_linearly_between_its_two_frames():
    # track 7 seen in frames 0 and 3, heading across +-pi; track 8 only in frame 1
    reports = [_report(0, [7], 10.0, 3.0, 100.0, 0.9), _report(1, [8]), _report(2, []),
               _report(3, [7], 13.0, -3.0, 130.0, 0.6)]  # fmt: skip
    out = fill_gaps(reports, 2)
    assert out[1].ids.tolist() == [8, 7] and out[2].ids.tolist() == [7]
    assert np.allclose(out[1].boxes[1, :3], [11.0, 1.0, 0.0]) and np.allclose(out[2].boxes[0, 0], 12.0)
    # the shorter way round through pi: 3.0 -> -3.0 passes 3.0 + (2 pi - 6) / 3 per frame
    step = (2 * np.pi - 6.0) / 3
    assert np.isclose(np.cos(out[1].boxes[1, 3]), np.cos(3.0 + step))
    assert np.isclose(np.sin(out[1].boxes[1, 3]), np.sin(3.0 + step))
    assert np.allclose(out[2].box2d[0], [120.0, 100.0, 170.0, 150.0])
    assert out[1].scores[1] == pytest.approx(0.6)  # the lower end's score
    assert out[0] is reports[0] and out[3] is reports[3]
    # a gap longer than allowed, or none allowed, stays empty
    assert fill_gaps(reports, 1)[2].ids.size == 0
    assert [len(r.ids) for r in fill_gaps(reports, 0)] == [1, 1, 0, 1]
    with pytest.raises(ValueError):
        fill_gaps(reports, -1)


def test_track_kitti_rejects_a_negative_gap(tmp_path, capsys):
    args = ["track", "kitti", str(tmp_path), "-o", str(tmp_path / "out"), "--offline-gap-frames", "-1"]
    assert main(args) != 0
    err = capsys.readouterr().err
    assert "--offline-gap-frames" in err and "Traceback" not in err


def test_offline_output_on_a_real_sequence_adds_rows_and_no_identities(shared_data, tmp_path):
    from rugslam.io import kitti_tracking as kt
    from rugslam.objects.tracking.kitti import track_kitti

    data = shared_data / "kitti_tracking"
    track_kitti(data, tmp_path / "online", ["0003"], ["Car"])
    track_kitti(data, tmp_path / "offline", ["0003"], ["Car"], offline_gap_frames=5)
    online, offline = (kt.read_objects(tmp_path / d / "0003.txt") for d in ("online", "offline"))
    assert len(offline) > len(online) and set(offline.track_id) == set(online.track_id)
    pairs = set(zip(offline.frame.tolist(), offline.track_id.tolist(), strict=True))
    assert len(pairs) == len(offline)  # still one row per track and frame
