"""Trace: how each sweep's registration was judged (rugslam.slam.verification), sweep by sweep.

    python tools/trace_registration.py BAG [--max-frames N] [--config FILE]

Runs the odometry and the map alone (as ``rugslam map --no-objects``) and prints one row per
sweep: the bar the check set, whether the sweep passed and after how many attempts, the share of
its registered points within the local map's reach (``slam.map_radius_m``), the aligned fraction
of its first attempt over those points (what the check judges) and over all of them (what it
judged before it had a reach), and the first attempt's rotation against the IMU's (deg; nan
without a trusted IMU). The README's "Far views" numbers come from it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from rugslam.config import load_config
from rugslam.errors import RugslamError
from rugslam.geometry import within_range
from rugslam.io.bag_reader import open_bag
from rugslam.pipeline import Pipeline
from rugslam.slam import verification


def trace(bag_path: Path, cfg, max_frames: int | None) -> list[str]:
    rows = [
        "| sweep | bar | passed | attempts | within reach | aligned (reach) | aligned (all) | vs IMU (deg) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    seen: dict = {}
    run, attempt = verification.Verifier.run, verification.Verifier._attempt

    def traced_run(self, source, points, target, T_pred, T_prev, threshold_m, R_imu=None):
        seen.clear()
        seen["bar"], seen["points"], seen["target"] = self.bar, points, target
        seen["outcome"] = run(self, source, points, target, T_pred, T_prev, threshold_m, R_imu)
        return seen["outcome"]

    def traced_attempt(self, *args, **kwargs):
        found = attempt(self, *args, **kwargs)
        seen.setdefault("first", found)
        return found

    verification.Verifier.run, verification.Verifier._attempt = traced_run, traced_attempt
    try:
        with open_bag(bag_path) as bag:
            pipeline = Pipeline.from_bag(bag, cfg, objects=False)
            reach = cfg.slam.map_radius_m
            for i, frame in enumerate(pipeline.frames(bag)):
                if max_frames is not None and i >= max_frames:
                    break
                pipeline.step(frame)
                first = seen.get("first")
                if first is None:
                    continue
                points, T = seen["points"], first.registration.T_target_source
                near = within_range(points, reach)
                d = cfg.slam.registration_check_distance_m
                everything = verification.aligned_fraction(points, T, seen["target"], d)
                o = seen["outcome"]
                rows.append(
                    f"| {i} | {seen['bar']:.3f} | {'yes' if o.ok else 'no'} | {o.attempts} | "
                    f"{len(near) / max(len(points), 1):.2f} | {first.aligned_fraction:.3f} | "
                    f"{everything:.3f} | "
                    f"{math.degrees(first.imu_disagreement_rad):.2f} |"
                )
                seen.clear()
            pipeline.close()
    finally:
        verification.Verifier.run, verification.Verifier._attempt = run, attempt
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--config", type=Path, default=None)
    args = parser.parse_args(argv)
    try:
        print("\n".join(trace(args.bag, load_config(args.config), args.max_frames)))
    except RugslamError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
