"""tools/bench_speed.py: variants parsed as written, one run timed from its own summary."""

from __future__ import annotations

import sys

from conftest import REPO
from odometry_sim import small_recording


def test_variants_and_one_timed_run(tmp_path_factory, tmp_path, capsys):
    sys.path.insert(0, str(REPO / "tools"))
    from bench_speed import main, parse_variant

    assert parse_variant("this") == ("this", REPO, None)
    label, checkout, config = parse_variant("old:/tmp/w/old:tools/configs/mapper_process.yaml")
    assert (label, str(checkout), str(config)) == ("old", "/tmp/w/old", "tools/configs/mapper_process.yaml")
    inline = tmp_path / "inline.yaml"
    inline.write_text("detection:\n  process: false\n")
    recording = small_recording(tmp_path_factory)
    assert main([str(recording), "--variant", "this", "--variant", f"inline::{inline}", "--repeat", "1"]) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith(f"| {recording.name} |")]
    assert [r.split(" | ")[1] for r in rows] == ["this", "inline"]
    assert all(float(r.split(" | ")[3]) > 0 and float(r.split(" | ")[4]) > 0 for r in rows)
    # the main thread's stages hold its detection stage; the clustering's CPU is reported either way
    main_ms, detect_ms, cluster_ms = (float(rows[0].split(" | ")[i]) for i in (5, 6, 7))
    assert main_ms > detect_ms > 0 and cluster_ms > 0


def test_a_variant_runs_its_own_checkout(tmp_path, monkeypatch):
    """The variant's checkout is what runs, also when the bench is started inside another one
    (``python -m`` would put the working directory ahead of PYTHONPATH)."""
    sys.path.insert(0, str(REPO / "tools"))
    from bench_speed import run_once

    checkout = tmp_path / "checkout"
    (checkout / "rugslam").mkdir(parents=True)
    (checkout / "rugslam" / "__init__.py").write_text("")
    # a stand-in `rugslam map` that writes a summary saying who it is
    (checkout / "rugslam" / "cli.py").write_text(
        "import json, pathlib, sys\n"
        "out = pathlib.Path(sys.argv[sys.argv.index('-o') + 1]); out.mkdir(parents=True, exist_ok=True)\n"
        "(out / 'summary.json').write_text(json.dumps({'sweeps': 7, 'wall_s': 2.0}))\n"
    )
    recording = tmp_path / "rec"
    (recording / "bag").mkdir(parents=True)
    monkeypatch.chdir(REPO)  # started in this repository, whose rugslam is the real one
    rate, _, sweeps = run_once(recording, checkout, None, True, tmp_path / "out")
    assert (rate, sweeps) == (3.5, 7)
