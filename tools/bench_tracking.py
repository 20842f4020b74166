"""KITTI tracking benchmark: rugslam's fusion tracker, its lidar-only mode and AB3DMOT, side by side.

    python tools/bench_tracking.py [--data ../shared/data/kitti_tracking] [--seqs ...]
    python tools/bench_tracking.py --ablation   # what limits the fusion tracker, change by change
    python tools/bench_tracking.py --bounds     # what the detections alone allow
    python tools/bench_tracking.py --cv         # leave-one-sequence-out choice of the defaults
    python tools/bench_tracking.py --switches [--switches-class Pedestrian]   # where the switches come from

The table: HOTA and MOTA under TrackEval's KITTI 2D-box protocol (MOTA of all output, and at
the best track-score threshold, chosen on the evaluated data itself: an upper bound), sAMOTA /
AMOTA / MOTA at 3D IoU 0.25 as AB3DMOT evaluates, devkit MOTA at 2D IoU 0.5, and the trackers'
frames per second (tracker alone: detections already in memory, no evaluation).

Parameters. The generic values (TrackingConfig.classes["default"]) are reasoned, not fitted
(see ClassTrackingConfig's docstring). ``--cv`` chooses the car and pedestrian entries (and
``image_box_assignment``) by leave-one-sequence-out cross-validation over CV_GRID: for each
sequence, the grid point that maximises TrackEval 2D MOTA + HOTA (counts summed) of the other
nine is applied to it, and the held-out results are summed; it prints the point chosen per
fold, so a choice that depends on which sequence is held out shows. The defaults are the
points the folds chose. Current grid: car image boxes only for tracks whose own projected 3D
box covers them (``image_box_min_own_iou`` 0.3), tracks and detections linked through one image
box (``image_link``) and no second 3D pass for once-measured tracks (all 10 folds), 10 coasting
frames (9 of 10), occluded tracks reported through 2 missed image boxes
(``report_occluded_frames``, all 10); pedestrian the 3D gate 1.5 m (8 of 10), 2 hits (9 of 10),
image-supported frames only, the paper's matching and no ``image_link`` (all 10), with
``image_box_min_own_iou`` 0.3 and ``report_occluded_frames`` 2 fixed outside the grid (CV_FIXED:
they change only sequence 0017's counts, so 0017's own fold cannot choose them). Then, per
fold, the offline output's gap (CV_OFFLINE_GAP) on that fold's choice: car 5 frames (8 of 10),
pedestrian mostly 3. Earlier grids chose car max-weight
matching and 1 hit (all 10), pedestrian 10 coasting frames and mean lidar score at least 1
(all 10), IoU image boxes (now the only CV_ASSIGNMENT), car image-supported frames only and
image-only tracks from any RRC score; pedestrian image-only tracks changed nothing the folds
preferred.

``--ablation`` starts from the paper's rule (centre-distance image boxes, every supported
frame reported, births need lidar and image, 3 hits, 5 coasting frames, Hungarian maximising
the number of gated pairs, zero velocity for new tracks) and changes one thing
at a time, cumulatively, printing TrackEval 2D MOTA / HOTA / IDSW per class.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.eval.hota import Clear, Hota, clear, combine, hota
from rugslam.eval.kitti_tracking import (
    KittiSequence,
    _trackeval_frames,
    _trackeval_prepare,
    evaluate_class,
    load_sequences,
)
from rugslam.io import kitti_tracking as kt
from rugslam.objects.tracking.kitti import (
    ground_projector,
    load_sequence,
    make_tracker,
    reports_to_kitti,
    run_tracker,
    track_kitti,
)
from rugslam.objects.tracking.offline import fill_gaps
from rugslam.objects.tracking.projection import projected_box2d
from rugslam.types import TrackReport

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti_tracking"
#: The offline output's gap (frames) in the table and the ablation: the one the --cv folds chose.
OFFLINE_GAP = 5
METHODS = [  # label, method, camera, offline gap (0: online)
    ("rugslam fusion", "rugslam", True, 0),
    (f"rugslam fusion, offline (gaps up to {OFFLINE_GAP} frames filled)", "rugslam", True, OFFLINE_GAP),
    ("rugslam lidar-only", "rugslam", False, 0),
    ("AB3DMOT", "ab3dmot", True, 0),
]
TYPES = ("Car", "Pedestrian")
#: The grid of --cv, per class entry; image_box_assignment (CV_ASSIGNMENT) is one setting for both.
CV_GRID = {
    "Car": {
        "max_coast": [5, 10],
        "new_track_max_speed_mps": [None, 30.0],
        "image_box_min_own_iou": [None, 0.3],
        "image_link": [False, True],
        "report_occluded_frames": [0, 2],
    },
    "Pedestrian": {
        "gate_3d_b_m": [1.0, 1.5, 2.0],
        "matching": ["paper", "max_weight"],
        "report_without_image": [True, False],
        "min_hits": [1, 2],
        "image_link": [False, True],
    },
}
# CV_FIXED, not in the pedestrian grid: image_box_min_own_iou (0.3) and report_occluded_frames (2),
# the values all ten car folds choose (0017's included). On the ten sequences both change a
# pedestrian result only in 0017, the one crowd (every other sequence's counts are identical with
# and without them: --cv prints it), so the fold that holds 0017 out sees an exact tie and its
# choice would be the grid's order.
CV_FIXED = {"Car": {}, "Pedestrian": {"image_box_min_own_iou": None, "report_occluded_frames": 0}}
#: --switches: the former defaults, compared with the current ones.
SWITCHES_FORMER = {"Car": {"report_occluded_frames": 0}, "Pedestrian": {"report_occluded_frames": 0}}
#: Gaps (frames) the offline output may fill, chosen by --cv after the online settings.
CV_OFFLINE_GAP = [0, 1, 2, 3, 5, 8]
CV_ASSIGNMENT = ["iou"]
#: The paper's rule, as the fusion tracker's options spell it.
PAPER = {"report_without_image": True, "image_birth_min_score": None, "lidar_birth_min_score": None,
         "report_min_score": None, "min_hits": 3, "max_coast": 5, "matching": "paper",
         "new_track_max_speed_mps": None, "image_box_min_own_iou": None, "image_link": False,
         "report_occluded_frames": 0}  # fmt: skip


class Runner:
    """The fusion tracker over the KITTI sequences in memory, scored per sequence (TrackEval 2D)."""

    def __init__(self, data: Path, seqs: list[str]) -> None:
        self.data, self.seqs = data, seqs
        self.inputs = {(s, t): load_sequence(data, s, t, True) for s in seqs for t in TYPES}
        self.gt = {s: kt.read_objects(data / "label_02" / f"{s}.txt") for s in seqs}
        self.project = {s: ground_projector(kt.read_calib(data / "calib" / f"{s}.txt")) for s in seqs}

    def reports(self, cfg: TrackingConfig, type_name: str, seq: str) -> list[TrackReport]:
        tracker = make_tracker("rugslam", cfg, type_name, self.project[seq], True)
        return run_tracker(tracker, self.inputs[seq, type_name].frames)[0]

    def run(
        self,
        cfg: TrackingConfig,
        type_name: str,
        seq: str,
        gap: int = 0,
        reports: list[TrackReport] | None = None,
    ) -> tuple[Clear, Hota]:
        """One sequence tracked (or its ``reports``) and scored; ``gap`` > 0: the offline output."""
        if reports is None:
            reports = self.reports(cfg, type_name, seq)
        reports = fill_gaps(reports, gap)
        size = (cfg.image_width_px, cfg.image_height_px)
        objs = reports_to_kitti(reports, type_name, 0, self.project[seq], size)
        frames = _trackeval_frames(
            _trackeval_prepare(KittiSequence(seq, self.gt[seq], objs), type_name.lower())[0]
        )
        return clear(frames), hota(frames)

    def all(self, cfg: TrackingConfig, type_name: str, gap: int = 0) -> dict[str, tuple[Clear, Hota]]:
        return {s: self.run(cfg, type_name, s, gap) for s in self.seqs}


def total(per: dict[str, tuple[Clear, Hota]], skip: str | None = None) -> tuple[Clear, Hota]:
    parts = [v for k, v in per.items() if k != skip]
    return sum((c for c, _ in parts), Clear()), combine([h for _, h in parts])


def with_entry(cfg: TrackingConfig, type_name: str, **values) -> TrackingConfig:
    name = type_name.lower()
    entry = cfg.for_class(name).model_copy(update=values)
    return cfg.model_copy(update={"classes": {**cfg.classes, name: entry}})


def cells(c: Clear, h: Hota) -> str:
    return f"{100 * c.mota:.2f} | {h.hota:.3f} | {h.deta:.3f} | {h.assa:.3f} | {c.idsw} | {c.fp} | {c.fn}"


def table(data: Path, seqs, cfg: TrackingConfig) -> str:
    lines = [
        "| tracker | class | HOTA | MOTA | MOTA best thr. | IDSW | sAMOTA | AMOTA | MOTA 3D best thr. "
        "| MOTA 3D | devkit MOTA 2D | FP | FN |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    speed = []
    with TemporaryDirectory() as tmp:
        for k, (label, method, camera, gap) in enumerate(METHODS):
            out = Path(tmp) / str(k)
            r = track_kitti(data, out, seqs, TYPES, method, camera, cfg, gap)
            if gap == 0:  # the offline output costs what the online one does, plus a pass over the file
                speed.append(f"| {label} | {r.fps:.0f} |")
            evaluated = load_sequences(data / "label_02", out, seqs)
            for cls in ("car", "pedestrian"):
                e = evaluate_class(evaluated, cls)
                te, avg = e.trackeval, e.recall_avg
                pct = (te.clear.mota, te.best.mota, None, avg.samota, avg.amota, avg.best_mota,
                       e.clear_3d.mota, e.clear_2d.mota)  # fmt: skip
                row = [label, cls, f"{e.hota.hota:.3f}"]
                row += [str(te.clear.idsw) if v is None else f"{100 * v:.2f}" for v in pct]
                row += [te.clear.fp, te.clear.fn]
                lines.append("| " + " | ".join(str(v) for v in row) + " |")
    return "\n".join(
        lines + ["", "| tracker | frames/s (tracker alone, both classes) |", "|---|---|"] + speed
    )


def ablation(runner: Runner) -> str:
    """From the paper's rule, one change at a time (cumulative), TrackEval 2D per class."""
    base = TrackingConfig()
    paper = base.model_copy(update={"image_box_assignment": "paper"})
    for t in TYPES:
        paper = with_entry(paper, t, **PAPER)
    steps = [("the paper's rule (3 hits, 5 coasting, births need lidar + image)", paper)]
    d = {t: base.for_class(t) for t in TYPES}
    changes = [
        ("image boxes re-assigned by IoU", "image_box_assignment"),
        ("confident lidar births without the image", "lidar_birth_min_score"),
        ("image-supported frames reported only", "report_without_image"),
        ("image-only tracks", "image_birth_min_score"),
        ("max-weight Hungarian matching", "matching"),
        ("second 3D pass for tracks measured once", "new_track_max_speed_mps"),
        ("coasting frames", "max_coast"),
        ("hits to confirm", "min_hits"),
        ("output threshold on the mean lidar score", "report_min_score"),
        ("image boxes kept from tracks whose 3D box does not cover them", "image_box_min_own_iou"),
        ("tracks and detections linked through one image box", "image_link"),
        ("occluded tracks reported through missed image boxes (frames)", "report_occluded_frames"),
    ]
    cfg = paper
    for label, field in changes:
        if field in TrackingConfig.model_fields:
            cfg = cfg.model_copy(update={field: getattr(base, field)})
            label += f" ({getattr(base, field)})"
        else:
            for t in TYPES:
                cfg = with_entry(cfg, t, **{field: getattr(d[t], field)})
            label += " (" + ", ".join(f"{t.lower()} {getattr(d[t], field)}" for t in TYPES) + ")"
        steps.append(("+ " + label, cfg))
    assert cfg == base, "the ablation's last step must be the defaults"
    lines = [
        "| step | Car MOTA | HOTA | DetA | AssA | IDSW | FP | FN "
        "| Pedestrian MOTA | HOTA | DetA | AssA | IDSW | FP | FN |",
        "|---|" + "---|" * 14,
    ]
    done: list[tuple[TrackingConfig, list[str]]] = []
    for label, cfg in steps:
        # a step that changes nothing (the default is the paper's value) is not run again
        row = next((r for c, r in done if c == cfg), None)
        if row is None:
            row = [cells(*total(runner.all(cfg, t))) for t in TYPES]
            done.append((cfg, row))
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    row = [cells(*total(runner.all(base, t, OFFLINE_GAP))) for t in TYPES]
    label = f"offline output: gaps up to {OFFLINE_GAP} frames filled (not online)"
    lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def cross_validate(runner: Runner, base: TrackingConfig, types: tuple[str, ...] = TYPES) -> str:
    """Leave-one-sequence-out choice over CV_GRID (per class) and CV_ASSIGNMENT.

    Criterion: TrackEval 2D MOTA + HOTA of the nine other sequences (counts summed). The image
    box assignment is chosen per class here too; the folds show whether both agree.
    """
    lines = []
    for t in types:
        names = ["image_box_assignment", *CV_GRID[t]]
        per = {}
        for combo in itertools.product(CV_ASSIGNMENT, *CV_GRID[t].values()):
            values = dict(zip(names, combo, strict=True))
            cfg = base.model_copy(update={"image_box_assignment": values.pop("image_box_assignment")})
            per[combo] = runner.all(with_entry(cfg, t, **values), t)
        held, chosen = {}, []
        for s in runner.seqs:
            score = {k: total(v, s) for k, v in per.items()}
            best = max(score, key=lambda k: score[k][0].mota + score[k][1].hota)
            held[s] = per[best][s]
            chosen.append(best)
            lines.append(f"  {t} held out {s}: chose {dict(zip(names, best, strict=True))}")
        c, h = total(held)
        lines.append(
            f"  {t} held-out TrackEval 2D: MOTA {100 * c.mota:.2f}, HOTA {h.hota:.3f}, IDSW {c.idsw}"
        )
        lines += _cv_offline(runner, base, t, names, chosen)
        lines.append(_fixed_rules(runner, base, t))
        everything = {k: total(v) for k, v in per.items()}
        top = sorted(everything, key=lambda k: -(everything[k][0].mota + everything[k][1].hota))[:5]
        for k in top:
            lines.append(f"    all ten, {dict(zip(names, k, strict=True))}: {cells(*everything[k])}")
    return "\n".join(lines)


def _fixed_rules(runner: Runner, base: TrackingConfig, t: str) -> str:
    """The sequences whose counts the rules kept out of the grid (CV_FIXED) change, on the defaults."""
    if not CV_FIXED[t]:
        return f"  {t}: no rule fixed outside the grid"
    on = runner.all(base, t)
    off = runner.all(with_entry(base, t, **CV_FIXED[t]), t)
    changed = [s for s in runner.seqs if cells(*on[s]) != cells(*off[s])]
    return f"  {t} rules fixed outside the grid {CV_FIXED[t]} change the counts of: {changed or 'none'}"


def _cv_offline(runner: Runner, base: TrackingConfig, t: str, names: list[str], chosen: list) -> list[str]:
    """The offline output's gap (CV_OFFLINE_GAP), per fold on the nine others, after its online choice."""
    scored: dict[tuple, dict[int, dict[str, tuple[Clear, Hota]]]] = {}
    for combo in set(chosen):  # each fold's online choice, tracked once, every gap scored on it
        values = dict(zip(names, combo, strict=True))
        cfg = base.model_copy(update={"image_box_assignment": values.pop("image_box_assignment")})
        cfg = with_entry(cfg, t, **values)
        reports = {s: runner.reports(cfg, t, s) for s in runner.seqs}
        scored[combo] = {
            g: {s: runner.run(cfg, t, s, g, reports[s]) for s in runner.seqs} for g in CV_OFFLINE_GAP
        }
    held, gaps = {}, []
    for s, combo in zip(runner.seqs, chosen, strict=True):
        score = {g: total(v, s) for g, v in scored[combo].items()}
        g = max(score, key=lambda k: score[k][0].mota + score[k][1].hota)
        held[s] = scored[combo][g][s]
        gaps.append(g)
    c, h = total(held)
    return [
        f"  {t} offline output, gap chosen per fold {gaps}: held-out TrackEval 2D: "
        f"MOTA {100 * c.mota:.2f}, HOTA {h.hota:.3f}, IDSW {c.idsw}"
    ]


def bounds(data: Path, seqs) -> str:
    """Detections alone, each frame on its own (no ids, so no IDSW), TrackEval 2D: what they allow."""
    lines = [
        "| class | boxes | min score | recall | precision | MOTA without IDSW |",
        "|---|---|---|---|---|---|",
    ]
    for t in TYPES:
        sums: dict[tuple[str, float], Clear] = {}
        for seq in seqs:
            gt = kt.read_objects(data / "label_02" / f"{seq}.txt")
            lidar = kt.read_lidar_detections(data / "detections" / "pointrcnn_3d" / t / f"{seq}.txt", t)
            image = kt.read_image_detections(data / "detections" / "rrc_2d" / t / f"{seq}.txt")
            project = ground_projector(kt.read_calib(data / "calib" / f"{seq}.txt"))
            b3 = kt.camera_to_ground(lidar.dims, lidar.loc, lidar.rotation_y)
            proj = np.nan_to_num(projected_box2d(b3, project, *kt.IMAGE_SIZE), nan=-1.0)
            for name, frame, box2d, score, thresholds in (
                ("RRC image boxes", image.frame, image.box2d, image.score, (0.0, 0.5, 0.8)),
                ("PointRCNN boxes projected", lidar.frame, proj, lidar.score, (-100.0, 0.0, 2.0, 4.0)),
            ):
                for thr in thresholds:
                    sel = score >= thr
                    n = int(sel.sum())
                    z = np.zeros(n)
                    objs = kt.KittiObjects(
                        frame[sel], np.arange(n), np.full(n, t), z, z.astype(int), z, box2d[sel],
                        np.ones((n, 3)), np.ones((n, 3)), z, score[sel],
                    )  # fmt: skip
                    frames = _trackeval_frames(_trackeval_prepare(KittiSequence(seq, gt, objs), t.lower())[0])
                    sums[name, thr] = sums.get((name, thr), Clear()) + clear(frames)
        for (name, thr), c in sums.items():
            mota = 100 * (c.tp - c.fp) / c.n_gt
            lines.append(f"| {t} | {name} | {thr:g} | {c.recall:.3f} | {c.precision:.3f} | {mota:.2f} |")
    return "\n".join(lines)


def switches(runner: Runner, cfg: TrackingConfig, type_name: str = "Car") -> str:
    """Where the identity switches (TrackEval 2D) come from, with the tracks' 3D states at each.

    A switch of ground-truth object g from hypothesis A to B at frame f is counted by: frames
    since g was last matched to A; whether B is an id g had before (flicker between tracks);
    and, from the tracker's 3D instances after frame f, how far A's and B's centres are from
    g's (< 2 m: both on g, duplicate tracks; otherwise one is another object's track that took
    g's image box; "none": deleted, or an image-only track without a 3D state).
    """
    counts: dict[str, int] = {}
    n = 0

    def add(key: str) -> None:
        counts[key] = counts.get(key, 0) + 1

    for seq in runner.seqs:
        tracker = make_tracker("rugslam", cfg, type_name, runner.project[seq], True)
        reports, states = [], []
        for fd in runner.inputs[seq, type_name].frames:
            reports.append(tracker.step(fd))
            states.append(dict(zip(tracker.life.ids.tolist(), tracker.kf.x[:, :3].copy(), strict=True)))
        gt = runner.gt[seq]
        objs = reports_to_kitti(
            reports, type_name, 0, runner.project[seq], (cfg.image_width_px, cfg.image_height_px)
        )
        frames = _trackeval_frames(_trackeval_prepare(KittiSequence(seq, gt, objs), type_name.lower())[0])
        centres = kt.camera_to_ground(gt.dims, gt.loc, gt.rotation_y)[:, :3]
        matches: list[tuple[int, int, int]] = []
        clear(frames, on_match=lambda f, g, h, out=matches: out.append((f, g, h)))
        last: dict[int, tuple[int, int]] = {}  # gt id -> (hypothesis, frame) of its last match
        had: dict[int, set[int]] = {}
        for f, g, h in matches:
            if g in last and last[g][0] != h:
                n += 1
                a, f_a = last[g]
                add("within 1 frame of the last match" if f - f_a == 1 else "after a gap of 2+ frames")
                add(f"in sequence {seq}")
                if h in had[g]:
                    add("back to an id the object had before")
                centre = centres[np.flatnonzero((gt.frame == f) & (gt.track_id == g))[0]]
                d = [states[f].get(i) for i in (a, h)]
                near = [
                    "none" if x is None else "< 2 m" if np.linalg.norm(x - centre) < 2 else ">= 2 m"
                    for x in d
                ]
                add(f"old track {near[0]}, new track {near[1]} from the object")
                if f - f_a > 1:
                    add(f"  of those after a gap: old track {near[0]}, new track {near[1]}")
            last[g] = (h, f)
            had.setdefault(g, set()).add(h)
    lines = [f"{type_name}: {n} identity switches (TrackEval 2D)"]
    lines += [f"  {v:4d}  {k}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--seqs", nargs="+", default=None)
    ap.add_argument("--cv", action="store_true", help="leave-one-sequence-out choice of the defaults")
    ap.add_argument("--ablation", action="store_true", help="the paper's rule, then one change at a time")
    ap.add_argument("--bounds", action="store_true", help="what the detections alone allow")
    ap.add_argument(
        "--switches",
        action="store_true",
        help="where the identity switches come from (the former defaults, then the defaults)",
    )
    ap.add_argument("--switches-class", choices=TYPES, default="Car", help="class of --switches")
    ap.add_argument("--cv-class", choices=TYPES, default=None, help="--cv of this class only (default: both)")
    args = ap.parse_args()
    seqs = args.seqs or sorted(p.stem for p in (args.data / "calib").glob("*.txt"))
    t0 = time.time()
    if args.bounds:
        print(bounds(args.data, seqs))
    if args.ablation or args.cv or args.switches:
        runner = Runner(args.data, seqs)
        if args.switches:
            cfg, t = TrackingConfig(), args.switches_class
            print(switches(runner, with_entry(cfg, t, **SWITCHES_FORMER[t]), t))
            print(switches(runner, cfg, t))
        if args.ablation:
            print(ablation(runner))
        if args.cv:
            types = TYPES if args.cv_class is None else (args.cv_class,)
            print(cross_validate(runner, TrackingConfig(), types))
    if not (args.bounds or args.ablation or args.cv or args.switches):
        print(table(args.data, seqs, TrackingConfig()))
    print(f"\n({len(seqs)} sequences, {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
