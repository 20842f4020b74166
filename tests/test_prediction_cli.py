from __future__ import annotations

import json

import numpy as np
from prediction_tracks import synthetic_tracks, write_track_file

from rugslam.cli import main

TINY_YAML = """prediction:
  conv_channels: 8
  feature_size: 16
  stage1_epochs: 3
  stage2_epochs: 1
  write_tolerance_mps: 0.3
"""


def test_train_then_eval_on_a_folder_of_3d_tracks(tmp_path, capsys):
    data = tmp_path / "tracks"
    data.mkdir()
    write_track_file(data / "a.txt", synthetic_tracks(10, 24, dim=3, seed=4), frame_step=2)
    write_track_file(data / "b.txt", synthetic_tracks(6, 24, dim=3, seed=5), frame_step=2)
    (tmp_path / "tiny.yaml").write_text(TINY_YAML)
    window = ["--past", "6", "--future", "8", "--hz", "5", "--config", str(tmp_path / "tiny.yaml")]
    model = tmp_path / "model"
    assert main(["predict", "train", str(data), "-o", str(model), *window, "--seed", "1", "-q"]) == 0
    assert (model / "weights.pt").is_file() and (model / "model.json").is_file()
    dump, scores = tmp_path / "d.npz", tmp_path / "s.json"
    args = ["predict", "eval", str(model), str(data), *window, "--best-of", "5", "20"]
    assert main([*args, "--dump", str(dump), "--json", str(scores)]) == 0
    out = capsys.readouterr().out
    for row in (
        "rugslam (K=1)",
        "rugslam (K=1, paper's selection)",
        "MANTRA best-of-5",
        "MANTRA best-of-20",
        "Kalman filter",
        "LSF",
        "constant velocity",
    ):
        assert f"| {row}" in out
    n = 16 * (24 - 14 + 1)
    d = np.load(dump)
    assert d["past"].shape == (n, 6, 3) and d["future"].shape == (n, 8, 3) and d["pred"].shape == (n, 8, 3)
    assert d["candidates"].shape[0] == n and d["candidates"].shape[2:] == (8, 3)
    assert d["track_id"].shape == (n,) and d["frame"].shape == (n,) and np.all(d["frame"] % 2 == 0)
    report = json.loads(scores.read_text())
    assert report["windows"] == n and list(report["horizons"]) == ["1s", "1.6s"]
    # The JSON agrees with the dump: rugslam K=1 ADE over the horizon.
    ade = np.linalg.norm(d["pred"] - d["future"], axis=-1).mean()
    assert abs(report["methods"]["rugslam (K=1)"]["ade_m"]["1.6s"] - ade) < 1e-9


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    assert (
        main(
            [
                "predict",
                "train",
                str(bad),
                "-o",
                str(tmp_path / "m"),
                "--past",
                "2",
                "--future",
                "2",
                "--hz",
                "1",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "4 or 5 columns" in err[0]
    assert (
        main(["predict", "eval", str(tmp_path), str(bad), "--past", "2", "--future", "2", "--hz", "1"]) == 2
    )
    assert "not a prediction model" in capsys.readouterr().err
