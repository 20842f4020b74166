"""Training MANTRA in the paper's stages, on windows of real or simulated tracks.

Stage 1 trains the two encoders and the decoder as an autoencoder (the future is
reconstructed from its own feature and the past's). Stage 2 freezes them and trains the
memory controller online: samples stream past the memory, each is scored by the error of
the futures the memory would give it, and the controller learns to write the ones the
memory gets wrong. The memory is emptied at the start of every epoch; the one left after the
last epoch, written by the trained controller, is the model's memory.

Stage 1, the long one, can be resumed: with a checkpoint folder, the network, optimiser and
random state are saved after every epoch (tensors + JSON, no pickles) and a later call with the
same data, shape and seed goes on from the last saved epoch under a fresh time budget; stage 2
and the selection then run again on the resumed weights.

Last, the selection blend (``predictor.Selection``) is fitted on held-out tracks: the given
validation windows, or a share of the training tracks kept out of both stages; then, on the
same tracks, the pool best-of-K's candidates are spread over (``spread.Spread``).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from rugslam.config import PredictionConfig
from rugslam.errors import RugslamError
from rugslam.io.files import atomic_path
from rugslam.objects.prediction.baselines import kalman_filter
from rugslam.objects.prediction.data import Windows, normalizer_for
from rugslam.objects.prediction.mantra import Mantra, MantraSpec, controller_loss, memory_error
from rugslam.objects.prediction.predictor import (
    ModelCard,
    PredictionModel,
    Predictor,
    Selection,
    blend,
    reference_distance,
)
from rugslam.objects.prediction.spread import Spread, spread_candidates

# Samples scored against the memory before it is written: a batch of them reads the same
# memory, which keeps stage 2 fast; small, so near-duplicates rarely enter together.
_WRITE_BATCH = 16
# Adam step size of the two-parameter controller: large, so a few hundred steps settle it.
_CONTROLLER_LR = 0.05
# Candidate acceleration noises (m/s^2) tried when the Kalman filter is fitted to the data.
_KF_ACCEL_GRID_MPS2 = (0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0)
# Blend parameters tried on the held-out tracks: weight spreads (m; 0 = the nearest
# candidate, 100 = their plain mean) and shares of the Kalman rollout (1 = the filter alone).
_BLEND_TEMPERATURES_M = (0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 100.0)
_BLEND_KF_WEIGHTS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
# Shares of the network's own guess from the past alone (1 = that guess alone).
_BLEND_OWN_WEIGHTS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
# Memories considered per best-of-K candidate (spread.py); the fit also tries the spread off.
_SPREAD_POOL_RATIOS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 6.0)
# Held-out windows scored per blend candidate (a sample keeps the fit to a second).
_MAX_SELECTION_WINDOWS = 20000

Progress = Callable[[str], None]
Clock = Callable[[], float]  # seconds


@dataclass
class StageLog:
    """What one stage did: per-epoch values and its wall time."""

    values: list[float]
    seconds: float
    held_out: list[float] = field(default_factory=list)  # per-epoch loss on held-out windows


def _seed_everything(seed: int) -> np.random.Generator:
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def canonical_windows(windows: Windows, rotate: bool, mirror: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """(past, future) float32 tensors in the canonical frame; ``mirror`` appends y-flipped copies."""
    norm = normalizer_for(windows.past, rotate)
    past, future = norm.forward(windows.past), norm.forward(windows.future)
    if mirror:
        flip = np.ones(windows.dim)
        flip[1] = -1.0
        past, future = np.concatenate([past, past * flip]), np.concatenate([future, future * flip])
    return torch.from_numpy(past.astype(np.float32)), torch.from_numpy(future.astype(np.float32))


def fit_kalman_noise(windows: Windows, hz: float, meas_std_m: float, max_windows: int = 20000) -> float:
    """Acceleration noise (m/s^2) of the grid whose Kalman rollout has the lowest training ADE."""
    rng = np.random.default_rng(0)
    idx = rng.permutation(len(windows))[:max_windows]
    past, future = windows.past[idx], windows.future[idx]

    def ade(accel: float) -> float:
        pred = kalman_filter(past, future.shape[1], 1.0 / hz, accel, meas_std_m)
        return float(np.linalg.norm(pred - future, axis=-1).mean())

    return min(_KF_ACCEL_GRID_MPS2, key=ade)


class Checkpoint:
    """Stage 1's state after an epoch, in a folder: ``state.pt`` (tensors, read with
    ``weights_only``) and ``state.json`` (epoch, losses, seconds, numpy random state, and the
    fingerprint of what is trained, so a checkpoint of other data or settings is refused)."""

    TENSORS, CARD = "state.pt", "state.json"

    def __init__(self, folder: str | Path, fingerprint: str) -> None:
        self.folder, self.fingerprint = Path(folder), fingerprint

    def load(self, net: Mantra, optimizer: torch.optim.Optimizer, rng: np.random.Generator) -> dict | None:
        """Restore net, optimiser and random state; the saved log, with the best epoch's
        weights under ``"best_state"`` (None: nothing to resume)."""
        if not (self.folder / self.CARD).is_file():
            return None
        try:
            card = json.loads((self.folder / self.CARD).read_text())
            blob = torch.load(self.folder / self.TENSORS, map_location="cpu", weights_only=True)
        except (OSError, json.JSONDecodeError, RuntimeError) as exc:
            raise RugslamError(f"{self.folder}: unreadable training checkpoint ({exc})") from exc
        if card.get("fingerprint") != self.fingerprint:
            raise RugslamError(
                f"{self.folder}: the checkpoint is of other data, shape, settings or seed; "
                "give another checkpoint folder"
            )
        net.load_state_dict(blob["net"])
        optimizer.load_state_dict(blob["optimizer"])
        torch.set_rng_state(blob["torch_rng"])
        rng.bit_generator.state = card["numpy_rng"]
        return {**card, "best_state": blob["best"] or None}

    def save(
        self,
        net: Mantra,
        optimizer: torch.optim.Optimizer,
        rng: np.random.Generator,
        log: dict,
        best_state: dict | None,
    ) -> None:
        blob = {
            "net": net.state_dict(),
            "optimizer": optimizer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "best": best_state or {},
        }
        card = {**log, "fingerprint": self.fingerprint, "numpy_rng": rng.bit_generator.state}
        with atomic_path(self.folder) as tmp:  # a kill mid-save keeps the previous epoch's
            tmp.mkdir()
            torch.save(blob, tmp / self.TENSORS)
            (tmp / self.CARD).write_text(json.dumps(card) + "\n")


def fingerprint(
    past: torch.Tensor, future: torch.Tensor, spec: MantraSpec, cfg: PredictionConfig, seed: int
) -> str:
    """Hash of the training samples, the model's shape, the settings and the seed."""
    h = hashlib.sha256()
    h.update(past.numpy().tobytes())
    h.update(future.numpy().tobytes())
    # what stage 1 does not read may change without refusing the checkpoint
    settings = cfg.model_dump(exclude={"max_train_minutes", "stage1_epochs", "model_dir", "candidate_spread"})
    h.update(json.dumps([repr(spec), settings, seed], sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def stage1_loss(pred: torch.Tensor, truth: torch.Tensor, kind: str) -> torch.Tensor:
    """Mean squared error (m^2, the paper's) or mean displacement (m: what ADE scores, and
    less pulled by the few windows no past could foretell) of (B, F, D) futures."""
    if kind == "mse":
        return torch.nn.functional.mse_loss(pred, truth)
    return torch.linalg.norm(pred - truth, dim=-1).mean()


def train_autoencoder(
    net: Mantra,
    past: torch.Tensor,
    future: torch.Tensor,
    cfg: PredictionConfig,
    rng: np.random.Generator,
    deadline: float,
    progress: Progress,
    checkpoint: Checkpoint | None = None,
    clock: Clock = time.monotonic,
    held_out: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> StageLog:
    """Stage 1: encoders + decoder reconstruct the future; returns the per-epoch mean loss.

    With ``held_out`` (past, future) windows, the weights of the epoch with the lowest loss on
    them are kept at the end (later epochs may overfit a small set; the budget then costs
    nothing but time). With a ``checkpoint`` it starts from the saved epoch (if any) and
    saves after every epoch; the log's seconds then include the earlier runs'."""
    params = [*net.past_encoder.parameters(), *net.future_encoder.parameters(), *net.decoder.parameters()]
    optimizer = torch.optim.Adam(params, lr=cfg.learning_rate)
    start, losses, first, earlier_s = clock(), [], 0, 0.0
    held_losses: list[float] = []
    best_state: dict | None = None
    saved = checkpoint.load(net, optimizer, rng) if checkpoint is not None else None
    if saved is not None:
        losses, first, earlier_s = list(saved["losses"]), int(saved["epochs"]), float(saved["seconds"])
        held_losses, best_state = list(saved["held_out_losses"]), saved["best_state"]
        progress(f"stage 1 resumed after epoch {first} ({earlier_s / 60:.1f} min so far)")
    net.train()
    for epoch in range(first, cfg.stage1_epochs):
        order = torch.from_numpy(rng.permutation(len(past)))
        total = 0.0
        for batch in order.split(cfg.batch_size):
            keep = (torch.rand(len(batch), 1) >= cfg.future_dropout).float()
            loss = stage1_loss(net.reconstruct(past[batch], future[batch], keep), future[batch], cfg.loss)
            if cfg.alone_loss_weight > 0:  # the decoder's guess from the past alone, on every sample
                alone = net.predict_alone(past[batch])
                loss = loss + cfg.alone_loss_weight * stage1_loss(alone, future[batch], cfg.loss)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(batch)
        losses.append(total / len(past))
        unit = "MSE m^2" if cfg.loss == "mse" else "mean displacement m"
        line = f"stage 1 epoch {epoch + 1}/{cfg.stage1_epochs}: loss {losses[-1]:.4f} ({unit})"
        if held_out is not None:
            held_losses.append(_held_out_loss(net, *held_out, cfg))
            if held_losses[-1] <= min(held_losses):
                best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            line += f", held out {held_losses[-1]:.4f}"
            net.train()
        progress(line)
        if checkpoint is not None:
            seconds = earlier_s + clock() - start
            log = {"epochs": epoch + 1, "losses": losses, "seconds": seconds, "held_out_losses": held_losses}
            checkpoint.save(net, optimizer, rng, log, best_state)
        if clock() > deadline:
            progress("stage 1 stopped by the time budget")
            break
    if best_state is not None:
        net.load_state_dict(best_state)
        progress(f"stage 1 keeps epoch {int(np.argmin(held_losses)) + 1} (lowest held-out loss)")
    net.eval()
    return StageLog(losses, earlier_s + clock() - start, held_losses)


def _held_out_loss(net: Mantra, past: torch.Tensor, future: torch.Tensor, cfg: PredictionConfig) -> float:
    """Stage 1's loss on held-out windows: reconstruction (future feature kept) + own guess."""
    net.eval()
    with torch.no_grad():
        loss = stage1_loss(net.reconstruct(past, future), future, cfg.loss)
        if cfg.alone_loss_weight > 0:
            loss = loss + cfg.alone_loss_weight * stage1_loss(net.predict_alone(past), future, cfg.loss)
    return float(loss)


def fill_memory(
    net: Mantra,
    past: torch.Tensor,
    future: torch.Tensor,
    order: np.ndarray,
    tolerance_m: torch.Tensor,
    k: int,
    optimizer: torch.optim.Optimizer | None = None,
) -> float:
    """Stream samples in ``order`` past an emptied memory, writing those the controller picks.

    With an optimizer the controller learns as it goes (stage 2); returns the mean loss.
    """
    net.memory.__init__(net.spec.feature_size)
    with torch.no_grad():
        past_feat, future_feat = net.past_encoder(past), net.encode_future(past, future)
    total = 0.0
    for batch in torch.from_numpy(order).split(_WRITE_BATCH):
        if len(net.memory) == 0:
            error = torch.ones(len(batch))  # an empty memory predicts nothing
        else:
            with torch.no_grad():
                index, _ = net.memory.read(past_feat[batch], k)
                cands = net.decode_memories(past[batch], past_feat[batch], index)
                error = memory_error(cands, future[batch], tolerance_m)
        write_prob = net.controller(error)
        loss = controller_loss(error, write_prob)
        if optimizer is not None:
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        total += float(loss.detach()) * len(batch)
        write = batch[write_prob.detach() > 0.5]
        if len(net.memory) == 0 and len(write) == 0:
            write = batch[:1]  # an empty memory always takes a sample, or it would stay empty
        net.memory.write(past_feat[write], future_feat[write])
    return total / len(order)


def train_controller(
    net: Mantra,
    past: torch.Tensor,
    future: torch.Tensor,
    cfg: PredictionConfig,
    hz: float,
    rng: np.random.Generator,
    deadline: float,
    progress: Progress,
    clock: Clock = time.monotonic,
) -> StageLog:
    """Stage 2: train the controller over epochs, then fill the final memory with it.

    An epoch starts only if it and the final pass (each about as long as the last epoch)
    fit before ``deadline``; the first epoch always runs, and the final pass only if it fits
    (else the memory the last epoch wrote is kept).
    """
    t = torch.arange(1, net.spec.future_steps + 1, dtype=torch.float32) / hz
    tolerance_m = cfg.write_tolerance_mps * t
    optimizer = torch.optim.Adam(net.controller.parameters(), lr=_CONTROLLER_LR)
    start, sizes, epoch_s = clock(), [], 0.0
    for epoch in range(cfg.stage2_epochs):
        if epoch > 0 and clock() + 2 * epoch_s > deadline:
            progress("stage 2 stopped by the time budget")
            break
        epoch_start = clock()
        loss = fill_memory(
            net, past, future, rng.permutation(len(past)), tolerance_m, cfg.num_candidates, optimizer
        )
        sizes.append(float(len(net.memory)))
        epoch_s = clock() - epoch_start
        progress(
            f"stage 2 epoch {epoch + 1}/{cfg.stage2_epochs}: controller loss {loss:.3f}, "
            f"{len(net.memory)} of {len(past)} samples written"
        )
    order = rng.permutation(len(past))
    if clock() + epoch_s <= deadline:
        with torch.no_grad():
            fill_memory(net, past, future, order, tolerance_m, cfg.num_candidates)
        sizes.append(float(len(net.memory)))
    else:  # no time for a pass with the trained controller: keep the last epoch's memory
        progress("stage 2: the final pass would overrun the budget; the last epoch's memory is kept")
    progress(f"final memory: {len(net.memory)} of {len(past)} samples")
    return StageLog(sizes, clock() - start)


def split_tracks(
    windows: Windows, fraction: float, rng: np.random.Generator
) -> tuple[Windows, Windows | None]:
    """(training, held-out) windows, holding out ``fraction`` of the tracks whole.

    Whole tracks, because a track's windows overlap (stride 1): a held-out window whose
    neighbour was trained on would flatter the fit. None when nothing can be held out.
    """
    keys = windows.source.astype(np.int64) * (1 << 32) + windows.track_id
    tracks = np.unique(keys)
    n_held = int(round(fraction * len(tracks)))
    if n_held == 0 or n_held == len(tracks):
        return windows, None
    held = np.isin(keys, rng.choice(tracks, n_held, replace=False))
    return windows.subset(np.flatnonzero(~held)), windows.subset(np.flatnonzero(held))


def fit_selection(model: PredictionModel, held_out: Windows, cfg: PredictionConfig) -> tuple[Selection, dict]:
    """The blend (temperature, Kalman share, own-guess share) with the lowest ADE + FDE on
    held-out windows.

    The grid holds the paper's rule (temperature 0, shares 0), so the blend does no worse than
    it there. Returns the selection and the held-out ADE/FDE (m) of the paper's rule and of it.
    """
    paper = Selection("nearest", cfg.selection_horizon_s, cfg.selection_min_steps)
    idx = np.random.default_rng(0).permutation(len(held_out))[:_MAX_SELECTION_WINDOWS]
    truth = held_out.future[idx]
    predictor = Predictor(model, num_candidates=cfg.num_candidates, selection=paper)
    out = predictor.predict_windows(held_out.past[idx])
    cands = out.candidates[:, : cfg.num_candidates]
    dist = reference_distance(cands, out.kalman, predictor.selection_steps)

    def score(t: float, kf: float, own: float) -> tuple[float, float]:
        err = np.linalg.norm(blend(cands, out.kalman, dist, t, kf, out.alone, own) - truth, axis=-1)
        return float(err.mean()), float(err[:, -1].mean())

    grid = {
        (t, kf, own): score(t, kf, own)
        for t in _BLEND_TEMPERATURES_M
        for kf in _BLEND_KF_WEIGHTS
        for own in _BLEND_OWN_WEIGHTS
        if kf + own <= 1.0 + 1e-9 and not (own == 1.0 and (kf > 0 or t > 0))  # own 1: one point
    }
    t, kf, own = min(grid, key=lambda key: sum(grid[key]))
    fitted = Selection("blend", paper.horizon_s, paper.min_steps, t, kf, own)
    log = {
        "held_out_windows": len(idx),
        "paper_ade_fde_m": list(grid[(0.0, 0.0, 0.0)]),
        "blend_ade_fde_m": list(grid[(t, kf, own)]),
    }
    return (fitted if cfg.selection_rule == "blend" else paper), log


def fit_spread(model: PredictionModel, held_out: Windows, cfg: PredictionConfig) -> tuple[Spread, dict]:
    """The spread of best-of-K (K = ``cfg.num_candidates``) with the lowest best-of-K ADE + FDE
    on held-out windows, with the model's fitted selection; off (the K most similar memories)
    is one point of the grid, so the spread does no worse than the paper's K there.

    Returns the spread and a log: held-out best-of-K ADE/FDE (m) off and with it.
    """
    k = cfg.num_candidates
    idx = np.random.default_rng(0).permutation(len(held_out))[:_MAX_SELECTION_WINDOWS]
    truth = held_out.future[idx]
    widest = Spread(True, max(_SPREAD_POOL_RATIOS))
    predictor = Predictor(model, num_candidates=k, spread=Spread())
    # the K most similar and, with room for the widest pool, the memories behind them
    out = predictor.predict_windows(held_out.past[idx], max(k, widest.memories_read(k)))
    k = min(k, out.candidates.shape[1])  # a memory smaller than K gives fewer, as predict() does

    def score(candidates: np.ndarray) -> tuple[float, float]:
        dist = np.linalg.norm(candidates[:, :k] - truth[:, None], axis=-1)  # (N, K, F)
        return float(dist.mean(-1).min(1).mean()), float(dist[:, :, -1].min(1).mean())

    grid = {Spread(): score(out.candidates)}
    for ratio in _SPREAD_POOL_RATIOS:
        grid[Spread(True, ratio)] = score(spread_candidates(out.selected, out.candidates, k, ratio))
    best = min(grid, key=lambda spread: sum(grid[spread]))
    log = {"spread_off_ade_fde_m": list(grid[Spread()]), "spread_ade_fde_m": list(grid[best])}
    return best, log


def train(
    windows: Windows,
    hz: float,
    cfg: PredictionConfig | None = None,
    seed: int = 0,
    max_minutes: float | None = None,
    progress: Progress | None = None,
    validation: Windows | None = None,
    checkpoint: str | Path | None = None,
    clock: Clock = time.monotonic,
) -> PredictionModel:
    """Train MANTRA on ``windows`` (tracks sampled at ``hz``) in both stages; deterministic per seed.

    ``max_minutes`` (default ``cfg.max_train_minutes``) bounds the wall time: stage 1 stops
    at 75 % of it, stage 2 (a few passes over the samples) fits in the rest. The selection
    blend is fitted on ``validation``, else on ``cfg.validation_fraction`` of the tracks,
    held out; with neither, the paper's rule is kept. ``checkpoint`` (a folder) makes stage 1
    resumable (see the module docstring); the budget is this call's. ``clock`` (s) measures
    the budget: wall time by default; ``time.process_time`` makes it CPU time, for benchmarks
    on a shared machine.
    """
    cfg = cfg or PredictionConfig()
    progress = progress or (lambda _msg: None)
    if len(windows) == 0:
        raise RugslamError("no training windows")
    budget_s = 60.0 * (max_minutes if max_minutes is not None else cfg.max_train_minutes)
    begin = clock()
    rng = _seed_everything(seed)
    if validation is None:
        windows, validation = split_tracks(windows, cfg.validation_fraction, rng)
    future_steps = windows.future.shape[1]
    spec = MantraSpec(
        windows.dim,
        windows.past.shape[1],
        future_steps,
        cfg.conv_channels,
        cfg.feature_size,
        cfg.residual_to_cv,
        -(-future_steps // cfg.decoder_max_steps),
        cfg.network,
        cfg.hidden_size,
    )
    net = Mantra(spec)
    past, future = canonical_windows(windows, cfg.rotate_to_heading, cfg.mirror_augment)
    accel = fit_kalman_noise(windows, hz, cfg.kf_meas_std_m) if cfg.fit_kf_noise else cfg.kf_accel_std_mps2
    progress(f"{len(windows)} windows ({len(past)} with mirrored copies); Kalman accel noise {accel} m/s^2")
    ckpt = None if checkpoint is None else Checkpoint(checkpoint, fingerprint(past, future, spec, cfg, seed))
    held = None
    if validation is not None and cfg.keep_best_epoch:
        held = canonical_windows(validation, cfg.rotate_to_heading, mirror=False)
    stage1 = train_autoencoder(
        net, past, future, cfg, rng, begin + 0.75 * budget_s, progress, ckpt, clock, held
    )
    stage2 = train_controller(net, past, future, cfg, hz, rng, begin + budget_s, progress, clock)
    model = PredictionModel(net, ModelCard(spec, hz, cfg.rotate_to_heading, accel, cfg.kf_meas_std_m))
    selection_log: dict = {}
    if validation is not None:
        model.card.selection, selection_log = fit_selection(model, validation, cfg)
        progress(f"selection on {selection_log['held_out_windows']} held-out windows: {model.card.selection}")
        if cfg.candidate_spread:
            model.card.spread, spread_log = fit_spread(model, validation, cfg)
            selection_log.update(spread_log)
            progress(f"best-of-{cfg.num_candidates} on the same windows: {model.card.spread}")
    else:
        model.card.selection = Selection("nearest", cfg.selection_horizon_s, cfg.selection_min_steps)
    model.card.training = {
        "seed": seed,
        "windows": len(windows),
        "samples": len(past),
        "stage1_loss": stage1.values,
        "stage1_loss_kind": cfg.loss,
        "stage1_held_out_loss": stage1.held_out,
        "stage1_s": round(stage1.seconds, 2),
        "memory_sizes": stage2.values,
        "stage2_s": round(stage2.seconds, 2),
        "write_tolerance_mps": cfg.write_tolerance_mps,
        **selection_log,
    }
    return model
