"""Trajectory prediction metrics: ADE and FDE at every whole second of the horizon.

ADE at t is the mean displacement (metres) over the predicted points up to t, FDE at t the
displacement at t; a point k (1-based) lies k / hz seconds after the present. Where a whole
second falls between points (e.g. 2.5 Hz), the last point before it is used and the column
is labelled with that point's real time. Best-of-K scores take, per window, the smallest
ADE and the smallest FDE over the K candidates (each minimised on its own, as Social-GAN and
MANTRA report them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rugslam.io.files import atomic_path, atomic_write_text
from rugslam.objects.prediction.baselines import constant_velocity, least_squares
from rugslam.objects.prediction.data import Windows
from rugslam.objects.prediction.predictor import PredictionError, Predictor, select


def horizons(future_steps: int, hz: float) -> list[tuple[str, int]]:
    """(label, number of points) at each whole second inside the horizon, then at its end."""
    steps = sorted({int(np.floor(s * hz + 1e-9)) for s in range(1, int(future_steps / hz) + 1)} - {0})
    steps = [k for k in steps if k < future_steps] + [future_steps]
    return [(f"{k / hz:g}s", k) for k in steps]


def displacement(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Euclidean distance (..., F) between predicted and true points (..., F, D), metres."""
    return np.linalg.norm(pred - truth, axis=-1)


def ade_fde(dist: np.ndarray, steps: int) -> tuple[float, float]:
    """Mean ADE and FDE (metres) over windows of (N, F) distances, at the first ``steps`` points."""
    return float(dist[:, :steps].mean()), float(dist[:, steps - 1].mean())


def best_of_k(dist: np.ndarray, steps: int) -> tuple[float, float]:
    """Best-of-K ADE and FDE (metres) of (N, K, F) candidate distances at ``steps`` points."""
    return float(dist[:, :, :steps].mean(-1).min(1).mean()), float(dist[:, :, steps - 1].min(1).mean())


@dataclass
class MethodScores:
    """ADE and FDE (metres) of one method at each horizon label."""

    name: str
    ade: dict[str, float] = field(default_factory=dict)
    fde: dict[str, float] = field(default_factory=dict)


@dataclass
class PredictionReport:
    """Scores of every method on a set of windows, and the K=1 predictions behind them."""

    horizons: list[tuple[str, int]]
    methods: list[MethodScores]
    windows: Windows
    pred: np.ndarray  # (N, F, D) rugslam K=1
    candidates: np.ndarray  # (N, K, F, D), K the largest asked
    from_kf: np.ndarray  # (N,) bool

    def table(self) -> str:
        """Markdown table: one row per method, ADE/FDE columns per horizon."""
        head = "| method | " + " | ".join(f"ADE/FDE {label}" for label, _ in self.horizons) + " |"
        rule = "|---|" + "---|" * len(self.horizons)
        rows = [
            f"| {m.name} | " + " | ".join(f"{m.ade[h]:.3f}/{m.fde[h]:.3f}" for h, _ in self.horizons) + " |"
            for m in self.methods
        ]
        return "\n".join([head, rule, *rows])

    def to_dict(self) -> dict:
        return {
            "windows": len(self.windows),
            "kalman_only_windows": int(self.from_kf.sum()),
            "horizons": {label: steps for label, steps in self.horizons},
            "methods": {m.name: {"ade_m": m.ade, "fde_m": m.fde} for m in self.methods},
        }

    def write_json(self, path: str | Path) -> None:
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    def write_npz(self, path: str | Path) -> None:
        """One row per window: past, future, pred (K=1), candidates, track_id, frame."""
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(
                f,
                past=self.windows.past,
                future=self.windows.future,
                pred=self.pred,
                candidates=self.candidates,
                track_id=self.windows.track_id,
                frame=self.windows.frame,
            )


def _scores(name: str, dist: np.ndarray, hs: list[tuple[str, int]]) -> MethodScores:
    score = best_of_k if dist.ndim == 3 else ade_fde
    scores = MethodScores(name)
    for label, steps in hs:
        scores.ade[label], scores.fde[label] = score(dist, steps)
    return scores


def evaluate(
    predictor: Predictor, windows: Windows, best_of: tuple[int, ...] = (5,), lsf_degree: int = 2
) -> PredictionReport:
    """Score rugslam (K=1), MANTRA best-of-K, the Kalman filter, LSF and constant velocity.

    Where the predictor blends, the paper's nearest-candidate selection is scored beside it.
    """
    if not best_of or min(best_of) < 1:
        raise PredictionError(f"--best-of needs K >= 1, got {' '.join(str(k) for k in best_of)}")
    memories = len(predictor.model.net.memory) if predictor.model is not None else None
    if memories is not None and max(best_of) > memories:
        # more would silently be the best of all memories, under a K that was never drawn
        raise PredictionError(f"--best-of {max(best_of)}: the model holds only {memories} memories")
    f = windows.future.shape[1]
    if f > predictor.future_steps:
        raise PredictionError(f"the model predicts {predictor.future_steps} steps, {f} were asked")
    out = predictor.predict_windows(windows.past, max((predictor.num_candidates, *best_of)))
    hs = horizons(f, predictor.hz)
    truth = windows.future
    methods = [_scores("rugslam (K=1)", displacement(out.selected[:, :f], truth), hs)]
    if predictor.model is not None and predictor.selection.rule != "nearest":
        # The paper's rule exactly: the nearest candidate over the rollout's first second.
        paper = replace(predictor.selection, rule="nearest", horizon_s=1.0, min_steps=1)
        steps = paper.steps(predictor.hz, predictor.future_steps)
        memories = out.candidates if out.nearest is None else out.nearest  # the K most similar
        nearest = select(memories[:, : predictor.num_candidates], out.kalman, paper, steps)
        methods.append(_scores("rugslam (K=1, paper's selection)", displacement(nearest[:, :f], truth), hs))
    if predictor.model is not None:
        cand = displacement(out.candidates[:, :, :f], truth[:, None])
        methods += [_scores(f"MANTRA best-of-{k}", cand[:, :k], hs) for k in sorted(set(best_of))]
    methods += [
        _scores("Kalman filter", displacement(out.kalman[:, :f], truth), hs),
        _scores(
            f"LSF (degree {lsf_degree})", displacement(least_squares(windows.past, f, lsf_degree), truth), hs
        ),
        _scores("constant velocity", displacement(constant_velocity(windows.past, f), truth), hs),
    ]
    return PredictionReport(hs, methods, windows, out.selected[:, :f], out.candidates[:, :, :f], out.from_kf)
