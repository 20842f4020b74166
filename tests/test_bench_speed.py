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
