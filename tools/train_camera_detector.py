"""Train rugslam's camera detector (the CenterNet-style network of
rugslam.objects.detection.camera.centernet) on the simulator's TRAINING scenarios, on the CPU.

Data: each training scenario (sim03..sim07, never the test ones sim00..sim02) is built whole
(its 120 s) and its camera rendered every ``--every-s`` seconds of simulated time, each image
with the actors' exact 2D boxes as objects.csv has them (``Camera.visible_boxes``: the box of
the 3D box's corners, for every actor that shows at least ``min_visible_pixels`` pixels).
With ``--crowd`` the same is done for each one's crowd variant (crowdNN: the same seed and
world with 30 pedestrians and 12 trolleys nearer the route, ``train_cluster_classifier.
crowd_scenario`` with its camera on), which is where most trolley examples come from, and with
``--near`` for each one's near variant (nearNN: ``NEAR_ACTORS``, the trolleys a few metres ahead).
Image k is rendered with appearance variant k mod ``--variants``: variant 0 is the scenario's
own actor colours, the others redraw them from further random streams of the same seed, so the
few actors of each scenario are seen in many clothes. Renders are 640 x 480, halved by area
averaging to the network's 320 x 240 (what the detector does to a 640 x 480 camera) and cached
in ``--work``; everything is drawn from the scenarios' seeds, so a rerun renders the same.

Training: the focal loss on Gaussian heatmaps (Objects as Points, eq. 1; elliptical Gaussians of
std 0.54 / 6 of the box's width and height, in cells, at least ``MIN_SIGMA``), L1 on the log
box size and on the centre offset at each object's centre cell; Adam with a one-cycle cosine
learning rate over ``--steps`` batches of images drawn at random (scenario images showing a
trolley ``TROLLEY_WEIGHT`` times as often); augmented by zoom-in crops, rolls about the image
centre (the robot rolls on rugged ground), horizontal flips, per-channel gains and channel
permutations (so that colour alone does not tell an actor). It stops early at ``--max-minutes``
of this process's CPU time (every torch thread counts). ``--hold-out simNN`` trains without
simNN and its variants and scores AP50 per class on simNN's images every ``--eval-every`` steps
(what chooses the step count and the score threshold; their CPU time is not counted).

    python tools/train_camera_detector.py [--work out/camera_train] [--crowd] [--near] [--steps 800] \
        [--max-minutes 35] [--hold-out sim07 --draw out/camera_draw]

writes rugslam/objects/detection/weights/camera_centernet.pt and .json (``-o`` elsewhere).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from rugslam.config import CameraDetectionConfig
from rugslam.io.weights import save_weights
from rugslam.objects.detection.camera.centernet import NECK, STRIDE, WIDTHS, build_network, decode
from rugslam.objects.detection.camera.detections import ImageDetections, clip_boxes, nms_per_class
from rugslam.objects.detection.camera.scoring import ImageScore
from rugslam.objects.detection.camera.shipped import CLASS_NAMES, DEFAULT_WEIGHTS, load_network
from rugslam.sim.appearance import actor_colours
from rugslam.sim.camera import Camera
from rugslam.sim.scenario import load_scenario
from rugslam.sim.simulator import build, stream
from rugslam.types import SemanticClass

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_cluster_classifier import crowd_scenario  # noqa: E402

TRAINING = ("sim03", "sim04", "sim05", "sim06", "sim07")
#: The near variants' pedestrians, trolleys and distance range from the leader's route (m): the
#: crowds' trolleys are mostly 10-30 m away (median 10-14 px tall at 320 x 240), the scenarios'
#: few, so a trolley a few metres ahead is rare in training without them.
NEAR_ACTORS = (10, 10, (1.0, 6.0))
INPUT_W, INPUT_H = 320, 240
#: cells, least std of a heatmap Gaussian (a far pedestrian is 1-2 cells wide)
MIN_SIGMA = 0.6
#: How much more often an image that shows a trolley is drawn for a batch.
TROLLEY_WEIGHT = 6.0
#: Least side of a zoom-in crop, a share of the image's (0.45: objects up to 2.2x as large; near
#: trolleys, up to 150 px tall at 320 x 240, are rare even in the near variants)
MIN_CROP = 0.45
#: Chance that a training image is rolled about its centre, and the most roll (deg) either way.
ROLL_PROBABILITY, MAX_ROLL_DEG = 0.5, 25.0
CLASS_INDEX = {int(SemanticClass.PERSON): 0, int(SemanticClass.TROLLEY): 1}


def training_scenario(name: str):
    """The Scenario of a training name: ``simNN`` as shipped, ``crowdNN`` simNN's crowd variant
    (tools/train_cluster_classifier.crowd_scenario: the same seed and world, 30 pedestrians and
    12 trolleys closer to the route) with its camera on, ``nearNN`` the same with the actors of
    ``NEAR_ACTORS`` (closer still: the trolleys the camera sees near)."""
    if name.startswith("crowd"):
        return crowd_scenario(name.replace("crowd", "sim"), camera=True)
    if name.startswith("near"):
        crowd = crowd_scenario(name.replace("near", "sim"), camera=True)
        persons, trolleys, spread = NEAR_ACTORS
        update = {"persons": persons, "trolleys": trolleys, "spread_m": spread}
        actors = crowd.actors.model_copy(update=update)
        return crowd.model_copy(update={"name": name, "actors": actors})
    return load_scenario(name)


def render_scenario(name: str, every_s: float, variants: int) -> tuple[np.ndarray, np.ndarray]:
    """Images (N, 240, 320, 3) uint8 of one training scenario (see :func:`training_scenario`)
    and its boxes (K, 6): image, class index, u_min, v_min, u_max, v_max in network px."""
    sim = build(training_scenario(name))
    seed = sim.scenario.seed
    cameras = [sim.camera] + [
        Camera(sim.scenario.sensors.camera, sim.rig.T_base_camera,
               actor_colours(sim.actors.actors, stream(seed, "appearance", v)))
        for v in range(1, variants)
    ]  # fmt: skip
    times = np.arange(every_s, sim.duration_s - 1e-6, every_s)
    centres, yaws = sim.actors.boxes(times)
    images, rows = [], []
    for k, t in enumerate(times):
        camera = cameras[k % len(cameras)]
        rendering = camera.render(sim.world, sim.actors, sim.robot, float(t), 0)
        rgb = rendering.image.data
        scale = INPUT_W / rgb.shape[1]
        images.append(cv2.resize(rgb, (INPUT_W, INPUT_H), interpolation=cv2.INTER_AREA))
        for m, box in enumerate(camera.visible_boxes(rendering, sim.actors, centres[k], yaws[k])):
            if box is not None:
                # pixel centres at integers at both sizes: u' = (u + 0.5) * scale - 0.5
                u = (np.asarray(box) + 0.5) * scale - 0.5
                rows.append([k, CLASS_INDEX[int(sim.actors.semantic[m])], *u])
    return np.stack(images), np.array(rows, np.float32).reshape(-1, 6)


def dataset(
    work: Path, names: list[str], every_s: float, variants: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The named training scenarios' images, boxes (box column 0 indexes the joined images) and
    each image's index in ``names``; each scenario rendered once and cached in ``work``."""
    images, boxes, source, offset = [], [], [], 0
    for name in names:
        cache = work / f"{name}_every{every_s:g}_v{variants}.npz"
        if not cache.is_file():
            t0 = time.process_time()
            im, bx = render_scenario(name, every_s, variants)
            np.savez_compressed(cache, images=im, boxes=bx)
            cpu = time.process_time() - t0
            print(f"{name}: {len(im)} images, {len(bx)} boxes rendered in {cpu:.0f} CPU s", flush=True)
        data = np.load(cache)
        bx = data["boxes"].copy()
        bx[:, 0] += offset
        images.append(data["images"])
        boxes.append(bx)
        source.append(np.full(len(data["images"]), len(source)))
        offset += len(data["images"])
    return np.concatenate(images), np.concatenate(boxes), np.concatenate(source)


def augment(rgb: np.ndarray, boxes: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A randomly zoomed, rolled, flipped and recoloured copy of one image and its boxes (K, 5)
    cls + px."""
    h, w = rgb.shape[:2]
    boxes = boxes.copy()
    M = np.eye(3)
    if rng.random() < 0.5:  # zoom in: a crop of MIN_CROP-100 % of the image, scaled back up
        s = rng.uniform(MIN_CROP, 1.0)
        x0, y0 = rng.uniform(0, w * (1 - s)), rng.uniform(0, h * (1 - s))
        M = np.array([[1 / s, 0, -x0 / s], [0, 1 / s, -y0 / s], [0, 0, 1]])
    if rng.random() < ROLL_PROBABILITY:
        # the robot rolls on rugged ground and the camera with it: people lean in the picture.
        # A box's truth is the bounding box of its 3D box's corners, so a rolled box becomes the
        # bounding box of its rolled corners (larger than the rolled actor, as the truth is).
        roll = cv2.getRotationMatrix2D((w / 2, h / 2), rng.uniform(-MAX_ROLL_DEG, MAX_ROLL_DEG), 1.0)
        M = np.vstack([roll, [0, 0, 1]]) @ M
    if not np.allclose(M, np.eye(3)):
        rgb = cv2.warpAffine(rgb, M[:2], (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        corners = boxes[:, [1, 2, 3, 2, 3, 4, 1, 4]].reshape(-1, 4, 2)  # (K, 4 corners, u v)
        moved = corners @ M[:2, :2].T + M[:2, 2]
        boxes[:, 1:3], boxes[:, 3:5] = moved.min(axis=1), moved.max(axis=1)
        cx, cy = (boxes[:, 1] + boxes[:, 3]) / 2, (boxes[:, 2] + boxes[:, 4]) / 2
        boxes = boxes[(cx >= 0) & (cx <= w - 1) & (cy >= 0) & (cy <= h - 1)]
        boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0, w - 1)
        boxes[:, [2, 4]] = np.clip(boxes[:, [2, 4]], 0, h - 1)
    if rng.random() < 0.5:
        rgb = rgb[:, ::-1]
        boxes[:, [1, 3]] = (w - 1) - boxes[:, [3, 1]]
    x = rgb.astype(np.float32) / 255.0
    if rng.random() < 0.3:
        x = x[:, :, rng.permutation(3)]
    x = x * rng.uniform(0.75, 1.25, 3) * rng.uniform(0.7, 1.2)
    return np.clip(x, 0, 1).astype(np.float32).transpose(2, 0, 1), boxes


def targets(boxes: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Heatmaps (C, h, w), size and offset targets (2, h, w) and the centre-cell mask (h, w) of
    one image's boxes (K, 5) in input px, at the output stride."""
    heat = np.zeros((len(CLASS_NAMES), h, w), np.float32)
    size = np.zeros((2, h, w), np.float32)
    offset = np.zeros((2, h, w), np.float32)
    mask = np.zeros((h, w), np.float32)
    ys, xs = np.arange(h)[:, None], np.arange(w)[None, :]
    for c, u0, v0, u1, v1 in boxes:
        bw, bh = max(u1 - u0, 1.0) / STRIDE, max(v1 - v0, 1.0) / STRIDE
        cx, cy = (u0 + u1) / 2 / STRIDE, (v0 + v1) / 2 / STRIDE
        ix, iy = min(int(cx), w - 1), min(int(cy), h - 1)
        sx, sy = max(0.54 * bw / 6, MIN_SIGMA), max(0.54 * bh / 6, MIN_SIGMA)
        g = np.exp(-((xs - ix) ** 2) / (2 * sx**2) - ((ys - iy) ** 2) / (2 * sy**2))
        heat[int(c)] = np.maximum(heat[int(c)], g)
        size[:, iy, ix] = np.log(bw), np.log(bh)
        offset[:, iy, ix] = cx - ix, cy - iy
        mask[iy, ix] = 1.0
    return heat, size, offset, mask


def focal_loss(logits, gt):
    """Objects as Points eq. 1 (alpha 2, beta 4), normalised by the number of objects."""
    import torch
    from torch.nn import functional as F

    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = gt.eq(1).float()
    pos_loss = -F.logsigmoid(logits) * (1 - p) ** 2 * pos
    neg_loss = -F.logsigmoid(-logits) * p**2 * (1 - gt) ** 4 * (1 - pos)
    return (pos_loss.sum() + neg_loss.sum()) / pos.sum().clamp(min=1.0)


def predict(net, image: np.ndarray, min_score: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (K, 4) network px, scores (K,) and class indices (K,) of one cached 320 x 240 image,
    decoded, clipped and suppressed as the shipped detector does (its input is already this size)."""
    import torch

    cfg = CameraDetectionConfig()
    with torch.inference_mode():
        out = net(torch.from_numpy(image.transpose(2, 0, 1)[None].astype(np.float32) / 255.0))
    heat = torch.sigmoid(out["heat"][0]).numpy()
    b, sc, c = decode(heat, out["size"][0].numpy(), out["offset"][0].numpy(), min_score)
    dets = nms_per_class(ImageDetections(clip_boxes(b, INPUT_W, INPUT_H), sc, c), cfg.nms_iou)
    return dets.boxes, dets.scores, dets.classes


def evaluate(net, images: np.ndarray, boxes: np.ndarray, curve_score: float = 0.05) -> dict:
    """Held-out scores of the network on cached images and their boxes (K, 6): AP at 2D IoU 0.5
    per class (every true box must be found, as bench_camera's "all visible"), and per class the
    score threshold of the best F1 with its recall and false positives per image."""
    net.eval()
    acc = [ImageScore(0.5) for _ in CLASS_NAMES]
    for k, image in enumerate(images):
        b, sc, c = predict(net, image, curve_score)
        here = boxes[boxes[:, 0] == k]
        for ci, a in enumerate(acc):
            gt = here[here[:, 1] == ci, 2:]
            a.add(b[c == ci], sc[c == ci], gt, np.ones(len(gt), bool))
    out: dict = {}
    for name, a in zip(CLASS_NAMES, acc, strict=True):
        best = (-1.0, 0.0)
        for t in np.arange(0.1, 0.75, 0.05):
            r = a.recall(t)
            tp = r * a.positives
            fp = a.false_positives_per_image(t) * a.images
            f1 = 2 * tp / max(2 * tp + fp + (a.positives - tp), 1e-9)
            best = max(best, (f1, round(float(t), 2)))
        out[name] = {
            "ap50": round(a.ap(), 4), "positives": a.positives, "best_f1": round(best[0], 4),
            "best_f1_score": best[1], "recall_at_best": round(a.recall(best[1]), 4),
            "fp_per_image_at_best": round(a.false_positives_per_image(best[1]), 4),
        }  # fmt: skip
    net.train()
    return out


def draw(net, images: np.ndarray, boxes: np.ndarray, folder: Path, every: int, min_score: float) -> None:
    """PNGs of every ``every``-th image: true boxes thin white, detections coloured by class
    (person green, trolley orange) with their scores, at twice the network size."""
    folder.mkdir(parents=True, exist_ok=True)
    colour = {0: (0, 255, 0), 1: (0, 140, 255)}  # BGR
    for k in range(0, len(images), every):
        bgr = cv2.resize(images[k][:, :, ::-1], (2 * INPUT_W, 2 * INPUT_H), interpolation=cv2.INTER_NEAREST)
        for _, _c, *box in boxes[boxes[:, 0] == k]:
            u0, v0, u1, v1 = (2 * np.asarray(box)).astype(int)
            cv2.rectangle(bgr, (u0, v0), (u1, v1), (255, 255, 255), 1)
        b, sc, c = predict(net, images[k], min_score)
        for box, score, ci in zip(b, sc, c, strict=True):
            u0, v0, u1, v1 = (2 * box).astype(int)
            cv2.rectangle(bgr, (u0, v0), (u1, v1), colour[int(ci)], 2)
            cv2.putText(bgr, f"{score:.2f}", (u0, max(v0 - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        colour[int(ci)], 1)  # fmt: skip
        cv2.imwrite(str(folder / f"{k:04d}.png"), bgr)


def train(images: np.ndarray, boxes: np.ndarray, steps: int, batch: int, lr: float, seed: int,
          max_minutes: float, init: Path | None = None, held_out: dict[str, tuple] | None = None,
          eval_every: int = 1000, crowd: np.ndarray | None = None) -> tuple[object, dict]:  # fmt: skip
    """The trained network (eval mode) and what its training was; with ``held_out`` (name ->
    images, boxes) the held-out scores every ``eval_every`` steps and at the end (CPU time not
    counted).
    ``crowd`` (N,) bool marks crowd-variant images (never drawn more often for a trolley)."""
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = build_network(len(CLASS_NAMES))
    if init is not None:  # go on from earlier weights (a second budget after a first)
        net.load_state_dict(load_network(init)[0].state_dict())
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.05)
    per_image = [boxes[boxes[:, 0] == k, 1:] for k in range(len(images))]
    # trolleys are rare in the scenarios (one each, often out of view): images showing one are
    # drawn TROLLEY_WEIGHT times as often; not in the crowds, where most images show one (else
    # the crowds would be most of every batch, and few actors in view is the common case)
    crowd = np.zeros(len(images), bool) if crowd is None else crowd
    has_trolley = np.array([(b[:, 0] == 1).any() for b in per_image])
    weight = np.where(has_trolley & ~crowd, TROLLEY_WEIGHT, 1.0)
    weight /= weight.sum()
    h, w = -(-INPUT_H // STRIDE), -(-INPUT_W // STRIDE)
    t0 = time.process_time()
    done, recent, history, eval_cpu = 0, [], [], 0.0
    net.train()
    for step in range(steps):
        if time.process_time() - t0 - eval_cpu > 60 * max_minutes:
            print(f"stopped at the budget: {max_minutes} CPU min, step {step} of {steps}", flush=True)
            break
        pick = rng.choice(len(images), batch, p=weight)
        xs, hs, ss, os_, ms = [], [], [], [], []
        for k in pick:
            x, b = augment(images[k], per_image[k], rng)
            heat, size, offset, mask = targets(b, h, w)
            xs.append(x), hs.append(heat), ss.append(size), os_.append(offset), ms.append(mask)
        x = torch.from_numpy(np.ascontiguousarray(np.stack(xs)))
        heat, size, offset, mask = (torch.from_numpy(np.stack(a)) for a in (hs, ss, os_, ms))
        out = net(x)
        n = mask.sum().clamp(min=1.0)
        l_heat = focal_loss(out["heat"], heat)
        l_size = (torch.abs(out["size"] - size) * mask[:, None]).sum() / n
        l_off = (torch.abs(out["offset"] - offset) * mask[:, None]).sum() / n
        loss = l_heat + l_size + l_off
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        done = step + 1
        recent.append([loss.item(), l_heat.item(), l_size.item(), l_off.item()])
        if done % 100 == 0:
            m = np.mean(recent[-100:], axis=0)
            print(f"step {done}: loss {m[0]:.3f} (heat {m[1]:.3f}, size {m[2]:.3f}, offset {m[3]:.3f}), "
                  f"{(time.process_time() - t0 - eval_cpu) / 60:.1f} CPU min", flush=True)  # fmt: skip
        if held_out and (done % eval_every == 0 or done == steps):
            e0 = time.process_time()
            history.append({"step": done, **{n: evaluate(net, *d) for n, d in held_out.items()}})
            eval_cpu += time.process_time() - e0
            print(f"held out at step {done}: {json.dumps(history[-1])}", flush=True)
    info = {
        "steps": done,
        "batch": batch,
        "lr": lr,
        "seed": seed,
        # training alone: the held-out evaluations' CPU time is not in it
        "cpu_minutes": round((time.process_time() - t0 - eval_cpu) / 60, 2),
        "final_loss": float(np.mean(recent[-100:], axis=0)[0]) if recent else None,
    }
    if history:
        info["held_out_history"] = history
    return net.eval(), info


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--work", type=Path, default=Path("out/camera_train"), help="render cache")
    ap.add_argument("-o", "--output", type=Path, default=DEFAULT_WEIGHTS)
    ap.add_argument("--every-s", type=float, default=0.4, help="s of simulated time between images")
    ap.add_argument("--variants", type=int, default=4, help="actor appearance variants per scenario")
    ap.add_argument("--steps", type=int, default=800, help="batches")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (a second mostly spins when busy)")
    ap.add_argument("--max-minutes", type=float, default=35.0, help="CPU minutes of training at most")
    ap.add_argument("--init", type=Path, help="start from these weights (their JSON's history is kept)")
    ap.add_argument("--crowd", action="store_true", help="also the crowd variants (crowdNN)")
    ap.add_argument("--near", action="store_true", help="also the near variants (nearNN)")
    ap.add_argument("--hold-out", choices=TRAINING, help="score on it, train without it")
    ap.add_argument("--eval-every", type=int, default=1000, help="steps between held-out scores")
    ap.add_argument("--draw", type=Path, help="PNGs of the held-out images' detections here")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    args.work.mkdir(parents=True, exist_ok=True)
    scenarios = [n for n in TRAINING if n != args.hold_out]
    kinds = [k for k, on in (("crowd", args.crowd), ("near", args.near)) if on]
    names = scenarios + [n.replace("sim", k) for k in kinds for n in scenarios]
    t0 = time.process_time()
    images, boxes, source = dataset(args.work, names, args.every_s, args.variants)
    crowd = np.array([not names[k].startswith("sim") for k in source])
    # the held-out scenario and its variants, scored apart: the variants have the trolleys
    held_names = [] if args.hold_out is None else [args.hold_out]
    held_names += [n.replace("sim", k) for k in kinds for n in held_names]
    held = {n: dataset(args.work, [n], args.every_s, args.variants)[:2] for n in held_names}
    render_min = (time.process_time() - t0) / 60
    counts = {c: int((boxes[:, 1] == k).sum()) for k, c in enumerate(CLASS_NAMES)}
    print(f"{len(images)} images ({int(crowd.sum())} of variants), boxes {counts}", flush=True)
    before = json.loads(args.init.with_suffix(".json").read_text()) if args.init else None
    net, info = train(images, boxes, args.steps, args.batch, args.lr, args.seed, args.max_minutes, args.init,
                      held, args.eval_every, crowd)  # fmt: skip
    for name, data in held.items() if args.draw else ():
        draw(net, *data, args.draw / name, every=10, min_score=CameraDetectionConfig().min_score)
    if before is not None:  # the whole history: earlier rounds, then this one
        info["earlier_rounds"] = before.get("earlier_rounds", []) + [
            {k: before.get(k) for k in ("steps", "batch", "lr", "seed", "cpu_minutes")}
        ]
        earlier = sum(r["cpu_minutes"] for r in info["earlier_rounds"])
        info["total_cpu_minutes"] = round(info["cpu_minutes"] + earlier, 2)
    meta = {
        "class_names": list(CLASS_NAMES),
        "widths": list(WIDTHS),
        "neck": NECK,
        "stride": STRIDE,
        "input_width_px": INPUT_W,
        "input_height_px": INPUT_H,
        "trained_on": scenarios,
        "variants_of_them": kinds,
        "held_out": args.hold_out,
        "images": len(images),
        "boxes": counts,
        "every_s": args.every_s,
        "variants": args.variants,
        "threads": args.threads,
        **info,
    }
    save_weights(net, meta, args.output)
    print(json.dumps(meta, indent=1))
    print(f"weights written to {args.output} ({args.output.stat().st_size / 1e6:.2f} MB); "
          f"rendering {render_min:.1f} CPU min (skipped when cached)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
