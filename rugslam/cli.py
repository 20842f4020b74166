"""The `rugslam` command: parse, call the library, print.

Each subcommand is one small handler; the work happens in the library. Errors the user can
fix arrive as RugslamError and are printed as one line with exit status 2; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence

from rugslam import __version__
from rugslam.errors import RugslamError, UsageError

Handler = Callable[[argparse.Namespace], int | None]


# ---------------------------------------------------------------------------------------
# values checked before any work (one line, exit 2, instead of an error deep in the run)


def _positive(option: str, value: float | None, at_most: float = math.inf, unit: str = "") -> None:
    """``value`` (if given) must be finite, > 0 and <= ``at_most``."""
    if value is not None and not (math.isfinite(value) and 0 < value <= at_most):
        limit = f" and at most {at_most:g}{unit}" if math.isfinite(at_most) else ""
        raise UsageError(f"{option} {value:g}: must be a finite number above 0{limit}")


def _at_least(option: str, value: int | None, low: int) -> None:
    if value is not None and value < low:
        raise UsageError(f"{option} {value}: must be at least {low}")


class _TqdmHandler(logging.Handler):
    """Log records through tqdm.write, so a warning gets its own line above a progress bar."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(f"rugslam: {record.levelname.lower()}: {self.format(record)}", file=sys.stderr)
        except Exception:  # a logging failure must not end the run
            self.handleError(record)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ARG001
    """Python warnings (e.g. NoPointTimeWarning) as one line through tqdm, like log records."""
    from tqdm import tqdm

    tqdm.write(f"rugslam: warning: {message}", file=sys.stderr)


def _setup_logging() -> None:
    """Log records and Python warnings through tqdm.write: each on its own line, bar or not."""
    warnings.showwarning = _show_warning
    root = logging.getLogger()
    if not any(isinstance(h, _TqdmHandler) for h in root.handlers):
        handler = _TqdmHandler()
        handler.setLevel(logging.WARNING)  # a library's debug chatter stays out of the terminal
        root.addHandler(handler)
    root.setLevel(min(root.level or logging.WARNING, logging.WARNING))


def _terminate_as_interrupt(signum, frame) -> None:  # noqa: ARG001 - signal handler signature
    """SIGTERM outside a graceful block: unwind like Ctrl-C, so temporaries are removed."""
    raise KeyboardInterrupt


# ---------------------------------------------------------------------------------------
# handlers (imports are local so `rugslam --help` stays fast)


def _config_dump(args: argparse.Namespace) -> int:
    from rugslam.config import DEFAULT_HEADER, load_config, to_yaml

    sys.stdout.write(to_yaml(load_config(args.config), DEFAULT_HEADER))
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from rugslam.io.inspect import inspect_bag

    print(inspect_bag(args.bag).format())
    return 0


def _sim(args: argparse.Namespace) -> int:
    from rugslam.sim.record import record
    from rugslam.sim.scenario import MAX_DURATION_S, load_scenario

    _positive("--duration", args.duration, MAX_DURATION_S, " s")
    _at_least("--seed", args.seed, 0)
    scenario = load_scenario(args.scenario)
    summary = record(
        scenario,
        args.output,
        duration_s=args.duration,
        seed=args.seed,
        fmt=args.format,
        progress=not args.quiet,
    )
    print(summary.format())
    return 130 if summary.interrupted else 0


def _map(args: argparse.Namespace) -> int:
    from rugslam.config import load_config
    from rugslam.pipeline import run_map

    _at_least("--max-frames", args.max_frames, 1)
    cfg = load_config(args.config)
    for name in ("lidar_topic", "imu_topic", "camera_topic"):
        if getattr(args, name) is not None:
            setattr(cfg.io, name, getattr(args, name))
    if args.no_clean:
        cfg.mapping.clean = False
    run = run_map(
        args.bag,
        args.output,
        cfg,
        max_frames=args.max_frames,
        progress=not args.quiet,
        on_plan=lambda plan: print(plan.format(), flush=True),
        objects=not args.no_objects,
        report=not args.no_report,
    )
    print(run.format())
    return 130 if run.interrupted else 0


def _batch(args: argparse.Namespace) -> int:
    from rugslam.batch import run_batch
    from rugslam.config import load_config

    _at_least("--workers", args.workers, 1)
    cfg = load_config(args.config)

    def report(line: str) -> None:
        from tqdm import tqdm

        tqdm.write(line, file=sys.stderr)

    run = run_batch(
        args.bags, args.output, cfg, workers=args.workers, address=args.address,
        progress=not args.quiet, report=report,
    )  # fmt: skip
    print(run.format())
    if run.interrupted:
        return 130
    if run.failed:
        raise RugslamError(f"{len(run.failed)} of {len(run.rows)} bags failed (see {run.out / 'summary.md'})")
    return 0


def _detect(args: argparse.Namespace) -> int:
    from rugslam.config import load_config
    from rugslam.objects.detection.detect_bag import detect_bag

    _at_least("--max-frames", args.max_frames, 1)
    cfg = load_config(args.config)
    run = detect_bag(
        args.bag, args.output, cfg, args.lidar_topic, args.max_frames, not args.quiet, args.poses
    )
    print(run.format())
    return 0


def _eval_traj(args: argparse.Namespace) -> int:
    from rugslam.eval.trajectory import evaluate
    from rugslam.io.poses import read_poses

    _positive("--max-diff", args.max_diff, unit=" s")

    errors = evaluate(
        read_poses(args.estimate, args.format),
        read_poses(args.ground_truth, args.format),
        by="index" if args.format == "kitti" else "time",  # KITTI files carry no stamps
        max_diff_s=args.max_diff,
        alignment=args.align,
        delta=args.delta,
        delta_unit=args.delta_unit,
    )
    print(errors.format())
    return 0


def _eval_map(args: argparse.Namespace) -> int:
    from rugslam.eval.map_quality import evaluate_map
    from rugslam.io.files import atomic_write_text

    _positive("--voxel", args.voxel, unit=" m")
    quality = evaluate_map(args.sim_dir, args.out_dir, args.voxel)
    print(quality.format())
    if args.json:
        atomic_write_text(args.json, quality.to_json() + "\n")
    return 0


def _eval_run(args: argparse.Namespace) -> int:
    import json

    from rugslam.eval.run import evaluate_run
    from rugslam.io.files import atomic_write_text

    _positive("--voxel", args.voxel, unit=" m")
    scores = evaluate_run(args.sim_dir, args.out_dir, args.voxel)
    print(scores.format())
    if args.json:
        atomic_write_text(args.json, json.dumps(scores.to_dict(), indent=2) + "\n")
    if args.report:
        from rugslam.report import write_report

        print(f"report: {write_report(args.out_dir, scores=scores)}")
    return 0


def _track_kitti(args: argparse.Namespace) -> int:
    from rugslam.config import load_config
    from rugslam.objects.tracking.kitti import track_kitti

    cfg = load_config(args.config).tracking
    camera = not args.no_camera
    run = track_kitti(
        args.data_dir, args.output, args.seqs, args.classes, args.method, camera, cfg, args.offline_gap_frames
    )
    print(run.format())
    return 0


def _eval_kitti_tracking(args: argparse.Namespace) -> int:
    from rugslam.eval.kitti_tracking import evaluate_class, format_results, load_sequences

    seqs = load_sequences(args.gt_dir, args.result_dir, args.seqs)
    print(format_results([evaluate_class(seqs, c) for c in args.classes]))
    return 0


def _predict_train(args: argparse.Namespace) -> int:
    import torch

    from rugslam.config import load_config
    from rugslam.io.output_set import check_output_dir
    from rugslam.objects.prediction.data import load_windows
    from rugslam.objects.prediction.io import save_model
    from rugslam.objects.prediction.train import train

    _check_window_args(args)
    _positive("--max-minutes", args.max_minutes)
    _at_least("--threads", args.threads, 1)
    check_output_dir(args.output)  # before hours of training, not after
    torch.set_num_threads(max(1, args.threads))
    cfg = load_config(args.config).prediction
    windows = load_windows(args.data, args.past, args.future)
    progress = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    model = train(
        windows, args.hz, cfg, args.seed, args.max_minutes, progress, checkpoint=args.checkpoint
    )
    save_model(model, args.output)
    print(f"model written to {args.output}: {len(windows)} windows, {len(model.net.memory)} memories")
    return 0


def _predict_eval(args: argparse.Namespace) -> int:
    from rugslam.config import load_config
    from rugslam.eval.prediction import evaluate
    from rugslam.io.output_set import check_output_file
    from rugslam.objects.prediction.data import load_windows
    from rugslam.objects.prediction.io import load_model
    from rugslam.objects.prediction.predictor import Predictor

    _check_window_args(args)
    _at_least("--best-of", min(args.best_of), 1)
    for option, path in (("--dump", args.dump), ("--json", args.json)):
        if path:
            check_output_file(path, option)  # before the evaluation, not after its table
    cfg = load_config(args.config).prediction
    predictor = Predictor.for_model(load_model(args.model), cfg)
    predictor.check_rate(args.hz)
    predictor.check_past(args.past)
    windows = load_windows(args.data, args.past, args.future)
    report = evaluate(predictor, windows, tuple(args.best_of), cfg.lsf_degree)
    print(f"{len(report.windows)} windows, {int(report.from_kf.sum())} predicted by the Kalman filter alone")
    print(report.table())
    if args.dump:
        report.write_npz(args.dump)
    if args.json:
        report.write_json(args.json)
    return 0


def _check_window_args(args: argparse.Namespace) -> None:
    _at_least("--past", args.past, 2)
    _at_least("--future", args.future, 1)
    _positive("--hz", args.hz, unit=" Hz")


def _add_window_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--past", type=int, required=True, help="observed frames per window")
    p.add_argument("--future", type=int, required=True, help="predicted frames per window")
    p.add_argument("--hz", type=float, required=True, help="track sampling rate, Hz (frames per second)")
    p.add_argument("--config", help="YAML file to overlay on the defaults (its prediction section)")


# ---------------------------------------------------------------------------------------
# parser


def _add(sub: argparse._SubParsersAction, name: str, handler: Handler, help: str) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help, description=help)
    parser.set_defaults(func=handler)
    return parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rugslam",
        description="LiDAR-inertial SLAM, object tracking and clean static maps from ROS bags.",
    )
    parser.add_argument("--version", action="version", version=f"rugslam {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for unexpected errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    config = sub.add_parser("config", help="show the configuration")
    config_sub = config.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    dump = _add(config_sub, "dump", _config_dump, "print the effective configuration as commented YAML")
    dump.add_argument("--config", help="YAML file to overlay on the defaults")

    p = _add(sub, "inspect", _inspect, "summarise a bag: topics, rates, lidar fields, sensors, transforms")
    p.add_argument("bag", help="ROS1 .bag, ROS2 bag folder (sqlite3 or mcap), or .mcap file")

    p = _add(sub, "sim", _sim, "simulate a rugged-forest scenario into a bag plus exact ground truth")
    p.add_argument("scenario", help="scenario name (sim00..sim07, demo) or a scenario YAML file")
    p.add_argument("-o", "--output", required=True, help="output folder (bag/ and ground_truth/)")
    p.add_argument("--duration", type=float, default=None, help="seconds to simulate (default: scenario's)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: scenario's)")
    p.add_argument("--format", choices=["mcap", "ros1"], default="mcap", help="bag format (default: mcap)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = _add(sub, "map", _map, "a bag into poses, tracked objects, a clean static map, labels and timings")
    p.add_argument("bag", help="ROS1 .bag, ROS2 bag folder (sqlite3 or mcap), or .mcap file")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--config", help="YAML file to overlay on the defaults")
    p.add_argument("--lidar-topic", help="PointCloud2 topic (default: found by type)")
    p.add_argument("--imu-topic", help="Imu topic (default: found by type)")
    p.add_argument("--camera-topic", help="Image topic (default: found by type)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many sweeps")
    p.add_argument("--no-objects", action="store_true", help="odometry and maps only: no detection, tracking")
    p.add_argument("--no-clean", action="store_true", help="keep every point: labels all static, no removal")
    p.add_argument("--no-report", action="store_true", help="do not write report.html")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = _add(sub, "batch", _batch, "many bags, one `rugslam map` each, as Ray tasks (here or on a cluster)")
    p.add_argument("bags", nargs="+", metavar="BAG_OR_FOLDER", help="bags, or folders searched for bags")
    p.add_argument("-o", "--output", required=True, help="output folder: OUT/<bag name>/ per bag, summaries")
    p.add_argument("--workers", type=int, default=None, help="bags at once (default: every CPU)")
    p.add_argument("--address", help="an existing Ray cluster (HOST:PORT, ray://HOST:PORT, auto)")
    p.add_argument("--config", help="YAML file to overlay on the defaults, for every bag")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = _add(
        sub,
        "detect",
        _detect,
        "object detection: every sweep's boxes into detections_lidar.csv (and detections_image.csv with "
        "camera.detector onnx)",
    )
    p.add_argument("bag", help="ROS1 .bag, ROS2 bag folder (sqlite3 or mcap), or .mcap file")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--config", help="YAML file to overlay on the defaults (detection:, camera:)")
    p.add_argument("--lidar-topic", help="PointCloud2 topic (default: found by type)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many sweeps")
    p.add_argument(
        "--poses",
        help="TUM file of each sweep's pose (a map run's poses_tum.txt): also use the scene's memory "
        "(static clusters are not actors, movers come out as class other)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    track = sub.add_parser("track", help="track objects in detection files")
    track_sub = track.add_subparsers(dest="track_command", metavar="DATASET", required=True)
    p = _add(track_sub, "kitti", _track_kitti, "track a KITTI-layout folder into KITTI result files")
    p.add_argument("data_dir", help="folder with calib/, detections/pointrcnn_3d/, detections/rrc_2d/")
    p.add_argument("-o", "--output", required=True, help="output folder for SSSS.txt result files")
    p.add_argument("--seqs", nargs="+", default=None, help="sequences (default: every one in calib/)")
    p.add_argument("--classes", nargs="+", default=["Car", "Pedestrian"], help="default: Car Pedestrian")
    p.add_argument("--method", choices=["rugslam", "ab3dmot"], default="rugslam", help="default: rugslam")
    p.add_argument("--no-camera", action="store_true", help="lidar only: ignore the image detections")
    p.add_argument("--config", help="YAML file to overlay on the defaults (its tracking: section)")
    p.add_argument(
        "--offline-gap-frames",
        type=int,
        default=0,
        metavar="N",
        help="offline output: fill each track's gaps of up to N frames by interpolating between its "
        "two reported frames (needs the future; default 0: the online tracker's output)",
    )

    predict = sub.add_parser("predict", help="trajectory prediction: train MANTRA, score it")
    predict_sub = predict.add_subparsers(dest="predict_command", metavar="ACTION", required=True)
    p = _add(predict_sub, "train", _predict_train, "train MANTRA (both stages) on 'frame id x y [z]' files")
    p.add_argument("data", nargs="+", help="trajectory files or folders of .txt files")
    p.add_argument("-o", "--output", required=True, help="model folder to write")
    _add_window_args(p)
    p.add_argument("--max-minutes", type=float, default=None, help="training budget, min (default: config's)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (default 1: these small recurrent nets "
        "gain little from more, and lose much when the cores are shared)",
    )
    p.add_argument(
        "--checkpoint",
        help="folder for stage 1's state after every epoch; if it holds one (same data, settings, "
        "seed), training resumes from it under this run's budget",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p = _add(predict_sub, "eval", _predict_eval, "ADE/FDE of rugslam, MANTRA best-of-K, KF, LSF and CV")
    p.add_argument("model", help="model folder from `rugslam predict train`")
    p.add_argument("data", nargs="+", help="trajectory files or folders of .txt files")
    _add_window_args(p)
    p.add_argument("--best-of", type=int, nargs="+", default=[5], help="K of best-of-K rows (default: 5)")
    p.add_argument("--dump", help="write every window's past, future, prediction and candidates (.npz)")
    p.add_argument("--json", help="write the scores as JSON")

    evaluate = sub.add_parser("eval", help="score a stage's output against ground truth")
    eval_sub = evaluate.add_subparsers(dest="eval_command", metavar="WHAT", required=True)
    p = _add(eval_sub, "kitti-tracking", _eval_kitti_tracking, "KITTI tracking metrics per class")
    p.add_argument("gt_dir", help="folder of ground-truth label files SSSS.txt (label_02)")
    p.add_argument("result_dir", help="folder of result files SSSS.txt (from `rugslam track kitti`)")
    p.add_argument("--seqs", nargs="+", default=None, help="sequences (default: every result file)")
    p.add_argument("--classes", nargs="+", default=["car", "pedestrian"], help="default: car pedestrian")
    p = _add(eval_sub, "traj", _eval_traj, "ATE (after alignment) and RPE of an estimated trajectory")
    p.add_argument("estimate", help="estimated poses (TUM or KITTI file)")
    p.add_argument("ground_truth", help="ground-truth poses, same format")
    p.add_argument("--format", choices=["tum", "kitti"], default="tum", help="pose file format (default tum)")
    p.add_argument("--max-diff", type=float, default=0.02, help="s, largest stamp difference of a TUM pair")
    p.add_argument("--align", choices=["se3", "sim3", "none"], default="se3", help="alignment (default: se3)")
    p.add_argument("--delta", type=float, default=1, help="RPE step (default: 1)")
    p.add_argument("--delta-unit", choices=["frames", "m"], default="frames", help="RPE step unit")
    p = _add(eval_sub, "map", _eval_map, "clean-map scores: SA/DA/AA, PR/RR/F1 (0.2 m voxels), ghosts")
    p.add_argument("sim_dir", help="a `rugslam sim` output (bag/ and ground_truth/)")
    p.add_argument("out_dir", help="a `rugslam map` output of its bag (labels/, static_map.pcd, poses)")
    p.add_argument("--voxel", type=float, default=0.2, help="m, voxel of the ERASOR protocol (default 0.2)")
    p.add_argument("--json", help="write the counts and scores as JSON")
    p = _add(eval_sub, "run", _eval_run, "every score of a simulator run: ATE, MOTA/MOTP/OCA, ADE/FDE, map")
    p.add_argument("sim_dir", help="a `rugslam sim` output (bag/ and ground_truth/)")
    p.add_argument("out_dir", help="the `rugslam map` output of its bag")
    p.add_argument("--voxel", type=float, default=0.2, help="m, voxel of the map scores (default 0.2)")
    p.add_argument("--json", help="write the scores as JSON")
    p.add_argument("--report", action="store_true", help="(re)write OUT_DIR/report.html with these scores")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    try:
        return int(args.func(args) or 0)
    except RugslamError as exc:
        print(f"rugslam: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rugslam: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `rugslam config dump | head`
        return 0
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"rugslam: internal error: {type(exc).__name__}: {exc} (rerun with --debug for details)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
