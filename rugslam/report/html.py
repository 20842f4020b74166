"""report.html: one self-contained page about a run (images inline as base64, no script, no
network), for a person who would rather look than read.

:func:`write_report` reads a run's folder (what `rugslam map` wrote: poses, maps, tracks,
futures, timing.csv, summary.json) and writes ``report.html`` into it atomically. With the
run's simulator recording (``sim_dir``) the page also carries every score against its ground
truth (:mod:`rugslam.eval.run`).
"""

from __future__ import annotations

import base64
import csv
import html
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.outputs import BESIDE_TIMES, MAPPER_TIMES, REPORT_NAME
from rugslam.report import figures
from rugslam.results import Results, ResultsError
from rugslam.types import NS_PER_S

#: panels in the tracks figure
MOMENTS = 3


@dataclass
class Timing:
    """timing.csv: milliseconds per sweep and stage."""

    stages: list[str]
    ms: np.ndarray  # (sweeps, stages)
    mapper_cpu_ms: float | None = None  # mean CPU ms a sweep of the mapper's own thread (None: no column)
    clustering_cpu_ms: float | None = None  # mean CPU ms a sweep of the detection process (None: no column)


def read_timing(path: Path) -> Timing:
    """The ``<stage>_ms`` columns of timing.csv (total_ms left out: it is their sum; the
    mapper's own times too: they ran beside the stages, not in them)."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = [r for r in csv.reader(f) if r]
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: not readable ({type(exc).__name__})") from None
    if not rows:
        raise ResultsError(f"{path}: empty")
    beside = {"total_ms", *(f"{name}_ms" for name in BESIDE_TIMES)}
    cols = [i for i, name in enumerate(rows[0]) if name.endswith("_ms") and name not in beside]
    try:
        ms = np.array([[float(r[i]) for i in cols] for r in rows[1:]], float).reshape(-1, len(cols))
        mapper_cpu = _column_mean(rows, f"{MAPPER_TIMES[-1]}_ms")  # the mapper's own CPU time
        clustering_cpu = _column_mean(rows, "clustering_cpu_ms")
    except (ValueError, IndexError) as exc:
        raise ResultsError(f"{path}: malformed row ({exc})") from None
    return Timing([rows[0][i][: -len("_ms")] for i in cols], ms, mapper_cpu, clustering_cpu)


def _column_mean(rows: list[list[str]], name: str) -> float | None:
    """The mean of column ``name`` over the data rows (None: no such column, or no rows)."""
    if name not in rows[0] or len(rows) < 2:
        return None
    k = rows[0].index(name)
    return float(np.mean([float(r[k]) for r in rows[1:]]))


# ---------------------------------------------------------------------------------------
# the tracks figure's moments


def pick_moments(results: Results, count: int = MOMENTS) -> list[int]:
    """Sweep indices to show: in each of ``count`` equal stretches of the run (after its first
    tenth, while tracks are being confirmed), the sweep with the most tracks; none without tracks."""
    n = len(results.trajectory)
    counts = np.zeros(n, np.int64)
    for k in range(n):
        report = results._report(k)
        counts[k] = 0 if report is None else len(report.ids)
    # tracks only in the first tenth (a short run, an early false track) are shown from there
    start = n // 10 if counts[n // 10 :].any() else 0
    picks = []
    for part in np.array_split(np.arange(start, n), count):
        if len(part) and counts[part].max() > 0:
            best = part[counts[part] == counts[part].max()]
            picks.append(int(best[len(best) // 2]))  # the middle of the best: away from the stretch's ends
    return picks


def moment(results: Results, index: int) -> figures.Moment:
    """The tracks of sweep ``index`` with their last HISTORY_S of history and their futures."""
    stamp = int(results.trajectory.stamps_ns[index])
    objects = results.objects_at(stamp)
    oldest = stamp - int(figures.HISTORY_S * NS_PER_S)
    histories, futures = {}, {}
    for obj in objects:
        past = [o.box.center[:2] for o in results.track(obj.track_id) if oldest <= o.stamp_ns <= stamp]
        histories[obj.track_id] = np.array(past).reshape(-1, 2)
        try:
            futures[obj.track_id] = results.future(obj.track_id, stamp).positions[:, :2]
        except ResultsError:
            pass  # no prediction at that sweep
    return figures.Moment(stamp, results.trajectory.poses[index], objects, histories, futures)


# ---------------------------------------------------------------------------------------
# the page


CSS = """
body { font-family: -apple-system, "Segoe UI", "DejaVu Sans", Helvetica, Arial, sans-serif; color: #222;
       max-width: 1320px; margin: 0 auto; padding: 18px 28px 40px; background: #fafafa; }
h1 { font-size: 26px; margin: 6px 0 2px; }
h2 { font-size: 19px; margin: 30px 0 6px; border-bottom: 1px solid #ddd; padding-bottom: 4px; }
p.sub { color: #666; margin: 0 0 14px; font-size: 14px; }
p.note { color: #555; font-size: 13.5px; margin: 4px 0 10px; max-width: 1000px; }
figure { margin: 8px 0 4px; }
figure img { max-width: 100%; height: auto; border: 1px solid #e2e2e2; background: white; }
.cards { display: flex; flex-wrap: wrap; gap: 10px; margin: 10px 0; }
.card { background: white; border: 1px solid #e2e2e2; border-radius: 6px; padding: 8px 14px;
        min-width: 130px; }
.card .v { font-size: 20px; font-weight: 600; }
.card .k { font-size: 12px; color: #666; }
table { border-collapse: collapse; background: white; font-size: 14px; }
td, th { border: 1px solid #e2e2e2; padding: 4px 10px; text-align: left; }
th { background: #f0f0f0; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.stage { font-weight: 600; }
.warn { background: #fff4e5; border: 1px solid #f5c26b; padding: 6px 12px; border-radius: 6px; }
code { background: #eee; padding: 1px 4px; border-radius: 3px; }
"""


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'


def _cards(items: list[tuple[str, str]]) -> str:
    cells = "".join(
        f'<div class="card"><div class="v">{html.escape(v)}</div><div class="k">{html.escape(k)}</div></div>'
        for k, v in items
    )
    return f'<div class="cards">{cells}</div>'


def _scores_table(rows: list[tuple[str, str, str]]) -> str:
    e = html.escape
    body = "".join(
        f'<tr><td class="stage">{e(a)}</td><td>{e(b)}</td><td class="num">{e(c)}</td></tr>'
        for a, b, c in rows
    )
    return f"<table><tr><th>stage</th><th>score</th><th>value</th></tr>{body}</table>"


def _files_table(out: Path) -> str:
    rows = []
    for entry in sorted(out.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            size = f"{sum(1 for _ in entry.iterdir())} files"
        else:
            n = entry.stat().st_size
            size = f"{n / 1e6:.2f} MB" if n > 1e5 else f"{n} B"
        rows.append(f"<tr><td><code>{html.escape(entry.name)}{'/' if entry.is_dir() else ''}</code></td>"
                    f'<td class="num">{size}</td></tr>')  # fmt: skip
    return "<table><tr><th>file</th><th>size</th></tr>" + "".join(rows) + "</table>"


def _summary_cards(results: Results, duration_s: float) -> list[tuple[str, str]]:
    s = results.summary
    positions = results.trajectory.poses[:, :3, 3]
    length = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()) if len(positions) > 1 else 0.0
    tracks = len(results.track_ids())
    return [
        ("sweeps", f"{len(results.trajectory)}"),
        ("recording (s)", f"{duration_s:.1f}"),
        ("trajectory (m)", f"{length:.1f}"),
        ("sweeps / s (wall)", f"{s.get('sweeps_per_s', float('nan')):.2f}"),
        ("keyframes", f"{s.get('keyframes', 'n/a')}"),
        ("loop closures", f"{s.get('loop_closures', 'n/a')}"),
        ("failed registrations", f"{s.get('failed_registrations', 'n/a')}"),
        ("tracks", f"{tracks}"),
        ("raw / clean map points", f"{len(results.raw_map()):,} / {len(results.static_map()):,}"),
    ]


def _section(title: str, note: str, body: str) -> list[str]:
    """A titled part of the page: a note (HTML) saying what is shown, then the body."""
    return [f"<h2>{html.escape(title)}</h2>", f"<p class='note'>{note}</p>", body]


def render_report(out_dir: str | Path, scores=None) -> str:
    """The page's HTML for the run in ``out_dir``; ``scores`` a :class:`rugslam.eval.run.RunScores`."""
    out = Path(out_dir)
    results = Results.load(out)
    traj = results.trajectory
    if len(traj) == 0:
        raise ResultsError(f"{out}: the run has no sweeps")
    stamps = traj.stamps_ns
    positions = traj.poses[:, :3, 3]
    duration = (int(stamps[-1]) - int(stamps[0])) / NS_PER_S
    rate = (len(stamps) - 1) / duration if duration > 0 else None
    timing = read_timing(out / "timing.csv")
    summary = results.summary
    raw, clean = results.raw_map(), results.static_map()

    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>rugslam run: {html.escape(out.name)}</title><style>{CSS}</style></head><body>",
        f"<h1>rugslam run: {html.escape(str(summary.get('bag', out.name)))}</h1>",
        f"<p class='sub'>output <code>{html.escape(str(out))}</code> · rugslam "
        f"{html.escape(str(summary.get('rugslam_version', '?')))} · config sha256 "
        f"<code>{html.escape(str(summary.get('config_sha256', ''))[:12])}</code>"
        f"{' · <b>interrupted</b>' if summary.get('interrupted') else ''}"
        f"{' · lidar-only (no IMU)' if summary.get('lidar_only') else ''}</p>",
        _cards(_summary_cards(results, duration)),
    ]
    warnings = summary.get("warnings") or []
    if warnings:
        items = "".join(f"<li>{html.escape(str(w))}</li>" for w in warnings)
        parts.append(f"<div class='warn'><b>warnings</b><ul>{items}</ul></div>")

    parts += _section(
        "Trajectory over the static map",
        "The lidar's path from above (<code>poses_tum.txt</code>), over the clean map "
        "(<code>static_map.pcd</code>) drawn as the highest point of each cell, lighter is higher.",
        _img(figures.trajectory_figure(clean, positions), "trajectory over the static map"),
    )
    parts += _section(
        "Raw map and clean map",
        "Top-down, coloured by height on one scale. Left the map with everything (<code>raw_map.pcd</code>), "
        "the voxels the clean map lacks marked in red: what the tracks and the residual test removed as "
        "moving. Right the clean map (<code>static_map.pcd</code>).",
        _img(figures.maps_figure(raw, clean, positions), "raw map beside the clean map"),
    )
    picks = pick_moments(results)
    if picks:
        moments = [moment(results, k) for k in picks]
        parts += _section(
            "Tracked objects",
            f"As the paper's Figure 1, at a few moments: each confirmed track's last {figures.HISTORY_S:g} s "
            "(solid), its box now, its predicted future (dashed, a dot every 0.5 s, a cross at the horizon) "
            "and its class (<code>tracks.csv</code>, <code>futures.csv</code>), over the clean map; the "
            "arrow is the robot's heading.",
            _img(figures.tracks_figure(clean, moments, int(stamps[0])), "tracks at a few moments"),
        )
    else:
        parts += _section(
            "Tracked objects",
            "No confirmed tracks in this run (no objects found, or <code>--no-objects</code>).",
            "",
        )
    period = f" ({1e3 / rate:.0f} ms at {rate:.1f} Hz)" if rate else ""
    beside = (
        f" The clean map's mapper (removal and map update) runs beside these stages, in a process or "
        f"thread of its own: {timing.mapper_cpu_ms:.1f} CPU ms a sweep on average "
        "(<code>mapper_cpu_ms</code>)."
        if timing.mapper_cpu_ms is not None
        else ""
    )
    if timing.clustering_cpu_ms:  # 0 where nothing was detected (--no-objects)
        beside += (
            f" The detector clusters each sweep in a process of its own while the sweep registers: "
            f"{timing.clustering_cpu_ms:.1f} CPU ms a sweep on average (<code>clustering_cpu_ms</code>); "
            "the detection stage here is what the main process waited for it and the rest of detection."
        )
    parts += _section(
        "Time per stage",
        f"Milliseconds per sweep and stage (<code>timing.csv</code>), against the sensor's period{period}: "
        "below the dashed line is real time (times as the machine that ran it measured them)." + beside,
        _img(figures.timing_figure(timing.stages, timing.ms, rate), "time per stage"),
    )
    if scores is not None:
        parts += _section(
            "Scores against the simulator's ground truth",
            f"{scores.sweeps} sweeps of <code>{html.escape(str(scores.sim_dir))}</code>, as "
            "<code>rugslam eval run SIM_DIR OUT_DIR</code> prints them: tracking, prediction and map on "
            "rugslam's own poses and detections.",
            _scores_table(scores.rows()),
        )
    parts += ["<h2>Files</h2>", _files_table(out), "</body></html>"]
    return "\n".join(parts)


def write_report(out_dir: str | Path, sim_dir: str | Path | None = None, scores=None) -> Path:
    """Write ``out_dir/report.html`` (atomically) for the run in ``out_dir``; with ``sim_dir``
    (its `rugslam sim` recording) the scores against ground truth are computed and shown, or
    pass ``scores`` (a RunScores) already computed. Returns the page's path."""
    from rugslam.io.files import atomic_write_text

    out = Path(out_dir)
    if scores is None and sim_dir is not None:
        from rugslam.eval.run import evaluate_run

        scores = evaluate_run(sim_dir, out)
    page = render_report(out, scores)
    path = out / REPORT_NAME
    try:
        atomic_write_text(path, page)
    except OSError as exc:
        raise RugslamError(f"{path}: cannot write the report ({exc.strerror or exc})") from None
    return path
