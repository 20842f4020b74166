"""Trajectory prediction as a library call: tracks' histories in, batched futures out.

MANTRA proposes K candidate futures per track; the Kalman filter, rolled out over the
selection horizon (1 s), picks among them. ``Selection.rule`` says how:

- ``nearest``: the paper's rule, the candidate nearest to the rollout over the horizon.
- ``blend`` (default): candidates weighted by their agreement with the rollout over the horizon
  (Gaussian in their mean distance to it, spread ``temperature_m``), their weighted mean mixed
  with the rollout itself (share ``kf_weight``). Temperature 0 and weight 0 is the paper's rule;
  training fits both on held-out tracks, so the blend is never worse there than the paper's.
  The rollout share is the fallback: where no candidate agrees, the filter keeps the future sane.
  A third share (``own_weight``) goes to the network's own guess from the past alone
  (``Mantra.predict_alone``); the fit chooses it too, so it is used only where it helps.

The horizon is read in seconds but never covers fewer than ``min_steps`` points: at 2.5 Hz
1 s is 2 points, too few to tell candidates apart. A track whose history is shorter than
MANTRA's input is predicted by the Kalman filter alone.

The K candidates a caller gets (best-of-K) are either the K most similar memories' futures
(the paper's) or, with the model's ``Spread`` (``spread.py``), the selected future followed by
memories spread out by their end points; the selection itself always reads the
``num_candidates`` most similar.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from rugslam.config import SHIPPED_PREDICTION_MODEL, PredictionConfig, default
from rugslam.errors import RugslamError
from rugslam.objects.prediction.baselines import kalman_filter
from rugslam.objects.prediction.data import normalizer_for
from rugslam.objects.prediction.mantra import Mantra, MantraSpec
from rugslam.objects.prediction.spread import Spread, spread_candidates
from rugslam.types import Futures, s_to_ns


class PredictionError(RugslamError):
    """A prediction request does not fit the model (rate, dimension, horizon)."""


@dataclass
class Selection:
    """How the Kalman rollout turns K candidates into one future (see the module docstring)."""

    rule: str = default(PredictionConfig, "selection_rule")  # "nearest" (the paper) or "blend"
    horizon_s: float = default(PredictionConfig, "selection_horizon_s")  # s, the rollout compared
    min_steps: int = default(PredictionConfig, "selection_min_steps")  # points compared at least
    temperature_m: float = 0.0  # m, spread of the blend's weights; 0 = the nearest candidate alone
    kf_weight: float = 0.0  # share of the Kalman rollout in the blend, in [0, 1]
    own_weight: float = 0.0  # share of the network's guess from the past alone, kf + own <= 1

    def steps(self, hz: float, future_steps: int) -> int:
        """Points compared: those within the horizon, at least ``min_steps``, at most the future."""
        within = int(np.floor(self.horizon_s * hz + 1e-9))
        return max(1, min(future_steps, max(within, self.min_steps)))


@dataclass
class ModelCard:
    """What a trained model needs besides its weights; saved as JSON beside them."""

    spec: MantraSpec
    hz: float  # sampling rate of the training tracks
    rotate_to_heading: bool
    kf_accel_std_mps2: float
    kf_meas_std_m: float
    selection: Selection = field(default_factory=Selection)  # fitted on held-out tracks
    spread: Spread = field(default_factory=Spread)  # best-of-K's candidates, fitted on held-out tracks
    training: dict = field(default_factory=dict)  # what training did: windows, losses, minutes, seed


@dataclass
class PredictionModel:
    """A trained MANTRA network with its memory, and its card."""

    net: Mantra
    card: ModelCard


@dataclass
class WindowPrediction:
    """Predictions for (N, P, D) histories of one length."""

    selected: np.ndarray  # (N, F, D) metres, the K=1 prediction
    candidates: np.ndarray  # (N, K, F, D) metres, best-of-K's: most similar memory first, or spread
    kalman: np.ndarray  # (N, F, D) metres, the Kalman filter's rollout
    from_kf: np.ndarray  # (N,) bool, True where the Kalman filter predicted alone
    alone: np.ndarray | None = None  # (N, F, D) metres, the network's guess from the past alone
    nearest: np.ndarray | None = None  # (N, K', F, D) metres, the selection's input: most similar first


def reference_distance(candidates: np.ndarray, reference: np.ndarray, steps: int) -> np.ndarray:
    """(N, K) mean distance (m) of candidates (N, K, F, D) to ``reference`` (N, F, D) over
    the first ``steps`` points."""
    return np.linalg.norm(candidates[:, :, :steps] - reference[:, None, :steps], axis=-1).mean(axis=-1)


def select_nearest(candidates: np.ndarray, reference: np.ndarray, steps: int) -> np.ndarray:
    """Index (N,) of the candidate (N, K, F, D) nearest on average to ``reference`` (N, F, D)
    over its first ``steps`` points."""
    return np.argmin(reference_distance(candidates, reference, steps), axis=1)


def blend(
    candidates: np.ndarray,
    kalman: np.ndarray,
    dist: np.ndarray,
    temperature_m: float,
    kf_weight: float,
    alone: np.ndarray | None = None,
    own_weight: float = 0.0,
) -> np.ndarray:
    """(N, F, D) blend of candidates (N, K, F, D) with distances ``dist`` (N, K) to the rollout,
    the rollout (share ``kf_weight``) and the network's own guess ``alone`` (share ``own_weight``)."""
    if own_weight > 0:
        if alone is None:
            raise PredictionError("the selection blends the network's own guess, which was not computed")
        rest = (
            blend(candidates, kalman, dist, temperature_m, kf_weight / (1.0 - own_weight))
            if own_weight < 1
            else 0
        )
        return own_weight * alone + (1.0 - own_weight) * rest
    if temperature_m <= 0:
        weights = np.eye(dist.shape[1])[np.argmin(dist, axis=1)]
    else:
        logits = -0.5 * (dist / temperature_m) ** 2
        weights = np.exp(logits - logits.max(axis=1, keepdims=True))
        weights /= weights.sum(axis=1, keepdims=True)
    mix = np.einsum("nk,nkfd->nfd", weights, candidates)
    return (1.0 - kf_weight) * mix + kf_weight * kalman


def select(
    candidates: np.ndarray,
    kalman: np.ndarray,
    selection: Selection,
    steps: int,
    alone: np.ndarray | None = None,
) -> np.ndarray:
    """(N, F, D) the one future ``selection`` makes of candidates (N, K, F, D), the rollout and
    the network's own guess (needed where ``selection.own_weight`` > 0)."""
    dist = reference_distance(candidates, kalman, steps)
    if selection.rule == "nearest":
        return candidates[np.arange(len(candidates)), np.argmin(dist, axis=1)]
    s = selection
    return blend(candidates, kalman, dist, s.temperature_m, s.kf_weight, alone, s.own_weight)


class Predictor:
    """Futures of tracks from their histories: MANTRA + Kalman-filter selection and fallback.

    Without a model it is the Kalman filter alone (then ``future_steps`` and ``hz`` say what
    to predict). Histories are (L, D) positions in metres at consecutive frames of ``hz``.
    """

    def __init__(
        self,
        model: PredictionModel | None = None,
        *,
        num_candidates: int = 5,
        selection: Selection | None = None,
        future_steps: int | None = None,
        hz: float | None = None,
        kf_accel_std_mps2: float = 0.5,
        kf_meas_std_m: float = 0.05,
        spread: Spread | None = None,
    ) -> None:
        self.model = model
        self.num_candidates = num_candidates
        self.spread = spread or (model.card.spread if model is not None else Spread())
        if model is not None:
            card = model.card
            self.hz = card.hz
            self.future_steps = card.spec.future_steps
            self.kf_noise = (card.kf_accel_std_mps2, card.kf_meas_std_m)
            model.net.eval()
        else:
            if future_steps is None or hz is None:
                raise PredictionError("a predictor without a model needs future_steps and hz")
            self.hz, self.future_steps, self.kf_noise = hz, future_steps, (kf_accel_std_mps2, kf_meas_std_m)
        self.selection = selection or (model.card.selection if model is not None else Selection())
        if self.selection.rule not in ("nearest", "blend"):
            raise PredictionError(f"unknown selection rule {self.selection.rule!r} (nearest or blend)")
        self.selection_steps = self.selection.steps(self.hz, self.future_steps)

    @classmethod
    def from_config(cls, cfg: PredictionConfig) -> Predictor:
        """The configured predictor: the model in ``cfg.model_dir`` (``"shipped"``: the package's,
        trained on sim03..sim07), or the Kalman filter alone (``None``)."""
        from rugslam.objects.prediction.io import load_model, load_shipped_model

        if cfg.model_dir == SHIPPED_PREDICTION_MODEL:
            return cls.for_model(load_shipped_model(), cfg)
        if cfg.model_dir is None:
            kf = {"kf_accel_std_mps2": cfg.kf_accel_std_mps2, "kf_meas_std_m": cfg.kf_meas_std_m}
            return cls(
                None, num_candidates=cfg.num_candidates, future_steps=cfg.future_steps, hz=cfg.hz, **kf
            )
        return cls.for_model(load_model(cfg.model_dir), cfg)

    @classmethod
    def for_model(cls, model: PredictionModel, cfg: PredictionConfig) -> Predictor:
        """``model`` with the config's K and selection (its fitted blend, or the paper's rule)
        and its fitted spread of best-of-K, unless ``cfg.candidate_spread`` turns that off."""
        if cfg.selection_rule == model.card.selection.rule:
            selection = model.card.selection  # fitted with its own horizon
        else:
            selection = Selection(cfg.selection_rule, cfg.selection_horizon_s, cfg.selection_min_steps)
        spread = model.card.spread if cfg.candidate_spread else Spread()
        return cls(model, num_candidates=cfg.num_candidates, selection=selection, spread=spread)

    def check_rate(self, hz: float) -> None:
        """Refuse tracks sampled at another rate than the model was trained at."""
        if abs(hz - self.hz) > 1e-6 * self.hz:
            raise PredictionError(f"the model was trained on {self.hz:g} Hz tracks, not {hz:g} Hz")

    def check_past(self, past: int) -> None:
        """Refuse windows with another history length than the model was trained with."""
        if self.past_steps is not None and past != self.past_steps:
            raise PredictionError(f"the model was trained with --past {self.past_steps}, not --past {past}")

    @property
    def past_steps(self) -> int | None:
        """History length MANTRA needs; None without a model."""
        return None if self.model is None else self.model.card.spec.past_steps

    def kalman(self, past: np.ndarray, future_steps: int | None = None) -> np.ndarray:
        """The Kalman filter's (N, F, D) rollout of (N, L, D) histories."""
        return kalman_filter(past, future_steps or self.future_steps, 1.0 / self.hz, *self.kf_noise)

    def predict_windows(self, past: np.ndarray, k: int | None = None) -> WindowPrediction:
        """Predict (N, L, D) histories of one length; MANTRA reads the last P points."""
        k = k or self.num_candidates
        kalman = self.kalman(past)
        n = past.shape[0]
        if self.model is None or past.shape[1] < self.past_steps or n == 0:
            return WindowPrediction(kalman, np.repeat(kalman[:, None], k, axis=1), kalman, np.ones(n, bool))
        self._check_dim(past.shape[2])
        read = max(k, self.spread.memories_read(k), self.num_candidates)
        memories, alone = self.mantra_candidates(past[:, -self.past_steps :], read)
        # Selection among the K most similar memories (the paper's K), even if more were asked.
        nearest = memories[:, : self.num_candidates]
        selected = select(nearest, kalman, self.selection, self.selection_steps, alone)
        if self.spread.enabled:
            kk = min(k, memories.shape[1])
            candidates = spread_candidates(selected, memories, kk, self.spread.pool_ratio)
        else:
            candidates = memories[:, :k]
        return WindowPrediction(selected, candidates, kalman, np.zeros(n, bool), alone, nearest)

    def mantra_candidates(self, past: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(N, K, F, D) world-frame candidates of (N, P, D) histories, and (N, F, D) the
        network's own guess from the past alone."""
        norm = normalizer_for(past, self.model.card.rotate_to_heading)
        with torch.inference_mode():
            x = torch.from_numpy(norm.forward(past).astype(np.float32))
            cands = self.model.net.candidates(x, k).numpy().astype(np.float64)
            alone = self.model.net.predict_alone(x).numpy().astype(np.float64)
        return norm.inverse(cands), norm.inverse(alone)

    def predict(
        self, histories: Sequence[np.ndarray], track_ids: Sequence[int] | None = None, k: int | None = None
    ) -> Futures:
        """Futures of many tracks at once; histories may differ in length (each at least 1 point)."""
        k = k or self.num_candidates
        if not histories:
            raise PredictionError("no histories to predict")
        dims = {np.shape(h)[-1] for h in histories}
        if len(dims) != 1 or any(np.ndim(h) != 2 or len(h) == 0 for h in histories):
            raise PredictionError("histories must be non-empty (L, D) arrays of one dimension D")
        d = dims.pop()
        n = len(histories)
        kk = k if self.model is None else min(k, len(self.model.net.memory))
        selected = np.zeros((n, self.future_steps, d))
        candidates = np.zeros((n, kk, self.future_steps, d))
        from_kf = np.zeros(n, bool)
        # Batch by the length each history is read at: the last P points for MANTRA, else all.
        need = self.past_steps or max(len(h) for h in histories)
        lengths = np.array([min(len(h), need) for h in histories])
        for length in np.unique(lengths):
            rows = np.flatnonzero(lengths == length)
            past = np.stack([np.asarray(histories[i], np.float64)[-length:] for i in rows])
            out = self.predict_windows(past, kk)
            selected[rows], candidates[rows], from_kf[rows] = out.selected, out.candidates, out.from_kf
        ids = np.arange(n) if track_ids is None else np.asarray(track_ids)
        return Futures(ids.astype(np.int64), s_to_ns(1.0 / self.hz), selected, candidates, from_kf)

    def write_windows(self, past: np.ndarray, future: np.ndarray) -> int:
        """Offer (N, P, D) histories with their seen (N, F, D) futures to the memory controller;
        the windows it picks are written into the model's memory (in place). Returns how many."""
        from rugslam.objects.prediction.online import write_tolerance_m, write_windows

        if self.model is None or len(past) == 0:
            return 0
        self._check_dim(past.shape[2])
        card = self.model.card
        tolerance = write_tolerance_m(card.training, card.spec.future_steps, card.hz)
        return write_windows(
            self.model.net, past, future, tolerance, self.num_candidates, card.rotate_to_heading
        )

    def write_memory(self, track: np.ndarray, stride: int = 1) -> int:
        """Learn from a finished (L, D) track sampled at the model's rate (``hz``): its windows
        of P + F points, every ``stride`` frames, are offered to the controller (see
        ``write_windows``). A track shorter than P + F points teaches nothing. Returns the
        number of memories written."""
        from rugslam.objects.prediction.online import track_windows

        if self.model is None:
            return 0
        if np.ndim(track) != 2:
            raise PredictionError("a track to write must be an (L, D) array")
        past, future = track_windows(track, self.past_steps, self.future_steps, max(1, stride))
        return self.write_windows(past, future)

    def _check_dim(self, dim: int) -> None:
        if dim != self.model.card.spec.dim:
            raise PredictionError(f"the model predicts {self.model.card.spec.dim}D tracks, got {dim}D")
