"""CPU cost of the camera stage per sweep: the ONNX plug-in (cv2.dnn) on a recording's images,
and the lidar -> pixel projection the fusion tracker uses.

Without ``--model`` the network is a YOLOv5n-sized stand-in built and exported here (a plain
stride-2 conv backbone, heads at strides 8 / 16 / 32, 3 anchors, 80 classes: 25,200 rows at
640 x 640) with random weights (objectness biased low, as YOLOv5 initialises it, so that few rows pass
the score threshold, as in a trained model's output): it measures what cv2.dnn costs for a
network of that size, not what a trained detector finds. Pass a user's YOLO-style model with
``--model`` (and its layout and input size) to time that one instead.

Times are CPU seconds of this process (time.process_time: every thread OpenCV starts counts),
so other load on the machine does not inflate them. Per image: the whole ``detect`` call and,
separately, the network's forward pass alone (letterbox + decode + NMS = the difference).

    python tools/bench_camera.py --bag out/sim/demo/bag --frames 30
    python tools/bench_camera.py --bag BAG --model yolov8n.onnx --format yolov8 --input 640

With ``--sims`` it scores the shipped detector (``camera.detector: shipped``) on simulated
recordings (each ``SIM/bag`` + ``SIM/ground_truth``, from ``rugslam sim``): every image against
objects.csv's 2D boxes of the actors it shows, AP at 2D IoU 0.5 per class (all visible actors;
and with boxes under ``--min-height`` px as don't-care, KITTI's "moderate" height), recall and
false positives per image at ``camera.min_score``, and CPU ms per image of the whole ``detect``
call (torch threads: ``camera.shipped_threads``):

    python tools/bench_camera.py --sims out/test/sim00 out/test/sim01 out/test/sim02
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from rugslam.config import CameraDetectionConfig
from rugslam.io.bag_reader import open_bag
from rugslam.io.frames import find_topics
from rugslam.io.images import image_from_msg
from rugslam.objects.detection.camera import camera_stage, make_image_detector
from rugslam.objects.detection.camera.detections import to_rgb
from rugslam.objects.detection.camera.onnx import letterbox
from rugslam.objects.detection.camera.scoring import ImageScore
from rugslam.objects.detection.sim_truth import read_objects
from rugslam.objects.tracking.projection import projected_box2d
from rugslam.types import SemanticClass

CLASSES = {"person": int(SemanticClass.PERSON), "trolley": int(SemanticClass.TROLLEY)}


def yolo_sized_model(path: Path, size: int, classes: int = 80) -> tuple[Path, int, float]:
    """Export a YOLOv5n-sized network with random weights (layout yolov5: (1, N, 5 + classes));
    returns the file, its parameter count and its multiply-accumulates per image (GMAC)."""
    import torch

    def block(c_in: int, c_out: int) -> torch.nn.Sequential:
        return torch.nn.Sequential(
            torch.nn.Conv2d(c_in, c_out, 3, 2, 1), torch.nn.BatchNorm2d(c_out), torch.nn.SiLU(),
            torch.nn.Conv2d(c_out, c_out, 3, 1, 1), torch.nn.BatchNorm2d(c_out), torch.nn.SiLU(),
        )  # fmt: skip

    class Stand(torch.nn.Module):
        def __init__(self):
            super().__init__()
            widths = (16, 32, 64, 128, 256)
            pairs = zip((3, *widths[:-1]), widths, strict=True)
            self.stages = torch.nn.ModuleList(block(a, b) for a, b in pairs)
            self.heads = torch.nn.ModuleList(torch.nn.Conv2d(w, 3 * (5 + classes), 1) for w in widths[2:])

        def forward(self, x):
            feats = []
            for k, stage in enumerate(self.stages):
                x = stage(x)
                if k >= 2:
                    feats.append(x)
            rows = [h(f).flatten(2).transpose(1, 2) for h, f in zip(self.heads, feats, strict=True)]
            out = [r.reshape(1, -1, 5 + classes) for r in rows]
            return torch.cat(out, 1).sigmoid() * torch.tensor([size] * 4 + [1.0] * (1 + classes))

    torch.manual_seed(0)
    stand = Stand().eval()
    with torch.no_grad():  # objectness biased low as YOLOv5 initialises it: few rows pass min_score
        for head in stand.heads:
            head.bias.view(3, 5 + classes)[:, 4] = -4.6
    macs = []

    def count(conv: torch.nn.Conv2d, _inputs, output: torch.Tensor) -> None:
        macs.append(output.numel() * conv.weight[0].numel())

    hooks = [m.register_forward_hook(count) for m in stand.modules() if isinstance(m, torch.nn.Conv2d)]
    x = (torch.zeros(1, 3, size, size),)
    with torch.no_grad():
        stand(*x)
    for hook in hooks:
        hook.remove()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(stand, x, str(path), dynamo=False, opset_version=13)
    return path, sum(p.numel() for p in stand.parameters()), sum(macs) / 1e9


def score_sims(
    sims: list[Path], cfg: CameraDetectionConfig, min_height_px: float, curve_score: float
) -> dict:
    """AP / recall / false positives per class and CPU ms per image of the configured detector
    on each recording's images, and over all of them. The detector runs down to ``curve_score``
    so that AP sees the whole precision-recall curve; recall and false positives are counted at
    ``cfg.min_score``, what a run reports."""
    detector = make_image_detector(cfg.model_copy(update={"min_score": min(curve_score, cfg.min_score)}))
    result: dict = {"detector": cfg.detector, "min_score": cfg.min_score, "curve_score": curve_score,
                    "scenarios": {}}  # fmt: skip
    total = {(c, h): ImageScore(0.5) for c in CLASSES for h in ("all", "moderate")}
    all_ms: list[float] = []
    for sim in sims:
        truth = read_objects(sim / "ground_truth" / "objects.csv")
        seen = truth.select(truth.visible)
        per = {(c, h): ImageScore(0.5) for c in CLASSES for h in ("all", "moderate")}
        ms = []
        with open_bag(sim / "bag") as bag:
            topics = find_topics(bag)
            for _, _, msg in bag.messages([topics.camera]):
                image = image_from_msg(msg)
                rgb = to_rgb(image)
                t0 = time.process_time()
                dets = detector.detect(rgb)
                ms.append(1e3 * (time.process_time() - t0))
                here = seen.select(seen.stamp_ns == image.stamp_ns)
                for name, cid in CLASSES.items():
                    gt = here.box2d[here.classes == cid]
                    keep = dets.classes == cid
                    tall = (gt[:, 3] - gt[:, 1]) >= min_height_px
                    for h, must in (("all", np.ones(len(gt), bool)), ("moderate", tall)):
                        for acc in (per[(name, h)], total[(name, h)]):
                            acc.add(dets.boxes[keep], dets.scores[keep], gt, must)
        all_ms += ms
        result["scenarios"][sim.name] = _summary(per, cfg.min_score, ms)
    result["all"] = _summary(total, cfg.min_score, all_ms)
    return result


def _summary(scores: dict, min_score: float, ms: list[float]) -> dict:
    out: dict = {"images": len(ms), "cpu_ms_mean": round(float(np.mean(ms)), 2),
                 "cpu_ms_p95": round(float(np.percentile(ms, 95)), 2)}  # fmt: skip
    for (name, h), acc in scores.items():
        out[f"{name}_{h}"] = {
            "ap50": round(acc.ap(), 4),
            "recall": round(acc.recall(min_score), 4),
            "fp_per_image": round(acc.false_positives_per_image(min_score), 4),
            "positives": acc.positives,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sims", nargs="+", type=Path, help="score the shipped detector on these recordings")
    ap.add_argument("--weights", help="shipped detector weights (default: the package's)")
    ap.add_argument("--min-score", type=float, default=None, help="camera.min_score (default: config's)")
    ap.add_argument("--min-height", type=float, default=25.0, help="px, least height of a must-find box")
    ap.add_argument("--curve-score", type=float, default=0.05, help="least score kept for the AP curve")
    ap.add_argument("--bag", help="a bag with camera + camera_info (rugslam sim): ONNX timing")
    ap.add_argument("--model", help="YOLO-style ONNX model (default: the YOLOv5n-sized stand-in)")
    ap.add_argument("--format", choices=["yolov5", "yolov8"], default="yolov5")
    ap.add_argument("--input", type=int, default=640, help="px, square network input")
    ap.add_argument("--frames", type=int, default=30, help="images to time")
    ap.add_argument("--json", help="write the numbers here too")
    args = ap.parse_args()
    if args.sims:
        base = CameraDetectionConfig(detector="shipped", shipped_weights=args.weights)
        if args.min_score is not None:
            base = base.model_copy(update={"min_score": args.min_score})
        result = score_sims(args.sims, base, args.min_height, args.curve_score)
        _print_table(result)
        print(json.dumps(result, indent=1))
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
        return
    if not args.bag:
        raise SystemExit("give --bag (ONNX timing) or --sims (the shipped detector's accuracy)")

    with tempfile.TemporaryDirectory() as tmp:
        size: dict[str, float] = {}
        if args.model:
            model = Path(args.model)
        else:
            model, params, gmac = yolo_sized_model(Path(tmp) / "stand.onnx", args.input)
            size = {"params": params, "gmac": round(gmac, 3)}
        cfg = CameraDetectionConfig(
            detector="onnx", onnx_model=str(model), onnx_format=args.format,
            input_width_px=args.input, input_height_px=args.input, min_score=0.3,
        )  # fmt: skip
        detector = make_image_detector(cfg)
        with open_bag(args.bag) as bag:
            topics = find_topics(bag)
            stage = camera_stage(bag, topics, cfg, detector)
            if not stage.enabled:
                raise SystemExit(f"{args.bag}: its camera cannot be used (see the warning)")
            images = []
            for _, _, msg in bag.messages([topics.camera]):
                images.append(image_from_msg(msg))
                if len(images) >= args.frames:
                    break
        rgbs = [to_rgb(im) for im in images]
        detector.detect(rgbs[0])  # warm-up: OpenCV sets the network up on its first pass
        detect_s, forward_s, found = [], [], 0
        for rgb in rgbs:
            t0 = time.process_time()
            found += len(detector.detect(rgb))
            detect_s.append(time.process_time() - t0)
            blob = letterbox(rgb, args.input, args.input)[0]
            t0 = time.process_time()
            detector.net.setInput(blob)
            detector.net.forward()
            forward_s.append(time.process_time() - t0)
        # projection of 20 lidar boxes into the image, as the tracker does twice per frame
        rng = np.random.default_rng(0)
        boxes = np.column_stack([rng.uniform(3, 30, 20), rng.uniform(-8, 8, 20), np.zeros(20),
                                 rng.uniform(-3, 3, 20), np.full((20, 3), [0.6, 0.4, 1.7])])  # fmt: skip
        info = stage.geometry.info
        t0 = time.process_time()
        for _ in range(200):
            projected_box2d(boxes, stage.projector, info.width, info.height)
        project_ms = 1e3 * (time.process_time() - t0) / 200
    result = {
        "bag": args.bag,
        "model": str(args.model or "YOLOv5n-sized stand-in (random weights)"),
        **size,
        "input_px": args.input,
        "image_px": f"{rgbs[0].shape[1]}x{rgbs[0].shape[0]}",
        "images": len(rgbs),
        "detect_cpu_ms_mean": round(1e3 * float(np.mean(detect_s)), 2),
        "detect_cpu_ms_max": round(1e3 * float(np.max(detect_s)), 2),
        "forward_cpu_ms_mean": round(1e3 * float(np.mean(forward_s)), 2),
        "plugin_overhead_cpu_ms": round(1e3 * float(np.mean(detect_s) - np.mean(forward_s)), 2),
        "project_20_boxes_cpu_ms": round(project_ms, 3),
        "detections": found,
    }
    print(json.dumps(result, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")


def _print_table(result: dict) -> None:
    print(f"| scenario | class | AP50 all visible | AP50 >= 25 px tall | recall (score >= "
          f"{result['min_score']}) | FP / image | CPU ms / image |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    rows = {**result["scenarios"], "all": result["all"]}
    for name, r in rows.items():
        for c in CLASSES:
            a, m = r[f"{c}_all"], r[f"{c}_moderate"]
            print(f"| {name} | {c} | {a['ap50']:.3f} ({a['positives']}) | {m['ap50']:.3f} ({m['positives']}) "
                  f"| {a['recall']:.3f} | {a['fp_per_image']:.3f} | {r['cpu_ms_mean']:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
