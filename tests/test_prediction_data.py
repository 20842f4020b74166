from __future__ import annotations

import numpy as np
import pytest
from prediction_tracks import synthetic_tracks, write_track_file

from rugslam.objects.prediction.data import (
    TrajectoryDataError,
    load_windows,
    normalizer_for,
    read_track_file,
    track_windows,
)


def test_eth_file_frame_step_and_dimension(shared_data):
    tracks = read_track_file(shared_data / "eth_ucy/all_data/biwi_hotel.txt")
    assert tracks.frame_step == 10 and tracks.dim == 2
    assert np.all(np.diff(tracks.ids) >= 0)


def test_windows_follow_runs_of_consecutive_frames(tmp_path):
    # Track 0: frames 0..9 then a gap, 12..16; track 1: frames 0..3 (too short for 5).
    lines = [f"{f * 10} 0 {f} 0 1" for f in [*range(10), *range(12, 17)]] + [
        f"{f * 10} 1 0 {f} 2" for f in range(4)
    ]
    path = tmp_path / "t.txt"
    path.write_text("\n".join(lines))
    tracks = read_track_file(path)
    assert tracks.frame_step == 10 and tracks.dim == 3
    w = track_windows(tracks, past=3, future=2)
    assert len(w) == (10 - 5 + 1) + (5 - 5 + 1)  # runs of 10 and 5 frames
    assert np.all(w.track_id == 0)
    # The last window is frames 12..16: present (last observed) frame 14, future x = 15, 16.
    assert w.frame[-1] == 140 and np.allclose(w.future[-1, :, 0], [15, 16])
    assert np.allclose(np.diff(w.past[:, :, 0], axis=1), 1.0)


def test_load_windows_reads_a_folder(tmp_path):
    write_track_file(tmp_path / "a.txt", synthetic_tracks(4, 20, dim=3, seed=1))
    write_track_file(tmp_path / "b.txt", synthetic_tracks(3, 20, dim=3, seed=2))
    w = load_windows([tmp_path], past=5, future=5)
    assert len(w) == 7 * (20 - 10 + 1) and w.past.shape[1:] == (5, 3) and w.future.shape[1:] == (5, 3)
    assert set(w.source) == {0, 1} and len(w.sources) == 2


@pytest.mark.parametrize(
    "text, message",
    [
        ("1 2 3\n", "4 or 5 columns"),
        ("0 1 0 0\n0 1 1 1\n", "two observations at frame 0"),
        ("0 1 a b\n", "not a 'frame id x y"),
        ("0 1 0 0\n", "single frame"),
    ],
)
def test_bad_files_are_one_clear_error(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(TrajectoryDataError, match=message):
        read_track_file(path)


def test_no_window_and_empty_folder_errors(tmp_path):
    path = write_track_file(tmp_path / "short.txt", synthetic_tracks(2, 6))
    with pytest.raises(TrajectoryDataError, match="consecutive frames"):
        load_windows([path], past=4, future=4)
    (tmp_path / "empty").mkdir()
    with pytest.raises(TrajectoryDataError, match="no .txt"):
        load_windows([tmp_path / "empty"], 2, 2)


@pytest.mark.parametrize("dim", [2, 3])
def test_normaliser_puts_present_at_origin_heading_on_x_and_inverts(dim):
    tracks = np.stack(synthetic_tracks(6, 12, dim=dim))
    past, future = tracks[:, :8], tracks[:, 8:]
    norm = normalizer_for(past)
    p = norm.forward(past)
    assert np.allclose(p[:, -1], 0)
    heading = p[:, -1, :2] - p[:, 0, :2]
    assert np.allclose(heading[:, 1], 0, atol=1e-9) and np.all(heading[:, 0] > 0)
    if dim == 3:  # heights keep their differences
        assert np.allclose(p[..., 2], past[..., 2] - past[:, -1:, 2])
    assert np.allclose(norm.inverse(norm.forward(future)), future)
    cands = np.stack([future, future + 1.0], axis=1)  # (N, K, F, D) inverts too
    assert np.allclose(norm.inverse(norm.forward(cands)), cands)
