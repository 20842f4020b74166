from __future__ import annotations

import numpy as np
import pytest
import torch
from prediction_tracks import walker_windows

from rugslam.config import PredictionConfig
from rugslam.objects.prediction.io import load_model, save_model
from rugslam.objects.prediction.mantra import FutureDecoder, Memory
from rugslam.objects.prediction.predictor import PredictionError, Predictor, Selection, blend, select_nearest
from rugslam.objects.prediction.train import train

HZ = 5.0
TINY = PredictionConfig(
    past_steps=6,
    future_steps=8,
    hz=HZ,
    conv_channels=8,
    feature_size=16,
    stage1_epochs=8,
    stage2_epochs=3,
    write_tolerance_mps=0.3,
    # The paper's network and loss (the defaults, mlp + displacement, are tested in test_prediction_online)
    network="gru",
    loss="mse",
    alone_loss_weight=0.0,
)


@pytest.fixture(scope="module")
def windows(tmp_path_factory):
    return walker_windows(tmp_path_factory.mktemp("tracks"), 6, 8)


@pytest.fixture(scope="module")
def model(windows):
    # One thread: these networks are too small to gain from more, and the suite shares 2 cores.
    torch.set_num_threads(1)
    return train(windows, HZ, TINY, seed=3, max_minutes=1.0)


def test_stage1_reconstruction_error_falls(model):
    mse = model.card.training["stage1_loss"]
    assert len(mse) == TINY.stage1_epochs
    assert mse[-1] < 0.25 * mse[0]


def test_controller_writes_fewer_memories_than_samples(model):
    samples = model.card.training["samples"]
    assert 0 < len(model.net.memory) < samples
    assert model.net.memory.keys.shape == model.net.memory.values.shape == (len(model.net.memory), 16)


def test_memory_read_returns_the_most_cosine_similar_features():
    gen = torch.Generator().manual_seed(0)
    memory = Memory(8)
    keys = torch.randn(50, 8, generator=gen)
    memory.write(keys, torch.randn(50, 8, generator=gen))
    query = torch.randn(4, 8, generator=gen)
    index, sims = memory.read(query, 5)
    brute = torch.nn.functional.cosine_similarity(query[:, None], keys[None], dim=-1)
    assert torch.equal(index, torch.argsort(brute, dim=1, descending=True)[:, :5])
    assert torch.allclose(sims, brute.gather(1, index), atol=1e-6)
    # A stored key, scaled, reads back as itself (cosine ignores length).
    index, sims = memory.read(3.0 * keys[[7, 21]], 1)
    assert index[:, 0].tolist() == [7, 21] and torch.allclose(sims, torch.ones(2, 1))


def test_candidates_beat_a_still_prediction(model, windows):
    predictor = Predictor(model)
    out = predictor.predict_windows(windows.past)
    still = np.linalg.norm(windows.future - windows.past[:, -1:], axis=-1).mean()
    best = np.linalg.norm(out.candidates - windows.future[:, None], axis=-1).mean(-1).min(1).mean()
    assert out.candidates.shape == (len(windows), 5, 8, 3)
    assert best < 0.25 * still, (best, still, len(model.net.memory))


def test_selection_picks_the_candidate_nearest_the_kalman_rollout(model, windows):
    predictor = Predictor(model, selection=Selection("nearest", 1.0, 3))
    out = predictor.predict_windows(windows.past[:10])
    steps = predictor.selection_steps
    assert steps == 5  # 1 s at 5 Hz
    # the selection reads the K most similar memories (best-of-K's candidates may be spread)
    dist = np.linalg.norm(out.nearest[:, :, :steps] - out.kalman[:, None, :steps], axis=-1).mean(-1)
    chosen = np.linalg.norm(out.selected[:, :steps] - out.kalman[:, :steps], axis=-1).mean(-1)
    assert np.allclose(chosen, dist.min(1))
    assert select_nearest(np.array([[[[0.0]], [[1.0]]]]), np.array([[[0.9]]]), 1).tolist() == [1]


def test_kalman_filter_takes_over_for_short_histories(model, windows):
    predictor = Predictor(model, selection=Selection("nearest"))
    long, short, single = windows.past[0], windows.past[1][-3:], windows.past[2][-1:]
    futures = predictor.predict([long, short, single], track_ids=[10, 11, 12])
    assert futures.from_kf.tolist() == [False, True, True]
    assert futures.track_ids.tolist() == [10, 11, 12] and futures.step_ns == 200_000_000
    assert np.allclose(futures.selected[1], predictor.kalman(short[None])[0])
    assert np.allclose(futures.selected[2], single)  # one point: it stays where it is
    assert any(np.allclose(futures.selected[0], c) for c in futures.candidates[0])
    with pytest.raises(PredictionError, match="2D"):
        predictor.predict([long[:, :2]])


def test_saved_model_reloads_to_identical_predictions(model, windows, tmp_path):
    save_model(model, tmp_path / "m")
    again = load_model(tmp_path / "m")
    a = Predictor(model).predict_windows(windows.past[:40], 5)
    b = Predictor(again).predict_windows(windows.past[:40], 5)
    assert np.array_equal(a.candidates, b.candidates) and np.array_equal(a.selected, b.selected)
    assert again.card == model.card
    with pytest.raises(PredictionError, match="not a prediction model"):
        load_model(tmp_path)


def test_training_is_deterministic_with_a_seed(windows):
    cfg = TINY.model_copy(update={"stage1_epochs": 2, "stage2_epochs": 1})
    a, b = (train(windows, HZ, cfg, seed=5, max_minutes=1.0) for _ in range(2))
    pa = Predictor(a).predict_windows(windows.past[:30]).candidates
    assert np.array_equal(pa, Predictor(b).predict_windows(windows.past[:30]).candidates)
    assert a.card.training["stage1_loss"] == b.card.training["stage1_loss"]


def test_selection_horizon_covers_at_least_min_steps():
    assert Selection(horizon_s=1.0, min_steps=3).steps(2.5, 12) == 3  # 1 s is only 2 points
    assert Selection(horizon_s=1.0, min_steps=3).steps(10.0, 40) == 10
    assert Selection(horizon_s=1.0, min_steps=3).steps(10.0, 2) == 2  # never past the future


def test_blend_spans_nearest_mean_and_kalman():
    rng = np.random.default_rng(0)
    cands, kalman = rng.normal(0, 1, (6, 5, 4, 2)), rng.normal(0, 1, (6, 4, 2))
    dist = np.linalg.norm(cands - kalman[:, None], axis=-1).mean(-1)
    nearest = cands[np.arange(6), dist.argmin(1)]
    assert np.allclose(blend(cands, kalman, dist, 0.0, 0.0), nearest)
    assert np.allclose(blend(cands, kalman, dist, 1e-3, 0.0), nearest)
    assert np.allclose(blend(cands, kalman, dist, 1e6, 0.0), cands.mean(1))
    assert np.allclose(blend(cands, kalman, dist, 0.3, 1.0), kalman)
    assert np.allclose(blend(cands, kalman, dist, 0.0, 0.5), 0.5 * (nearest + kalman))


def test_fitted_blend_is_no_worse_than_the_papers_rule_on_held_out_tracks(model):
    log = model.card.training
    assert model.card.selection.rule == "blend" and log["held_out_windows"] > 0
    assert sum(log["blend_ade_fde_m"]) <= sum(log["paper_ade_fde_m"])
    assert log["windows"] < 24 * (30 - 14 + 1)  # the held-out tracks were not trained on


def test_strided_decoder_emits_every_frame():
    dec = FutureDecoder(3, 8, future_steps=10, stride=4)
    out = dec(torch.zeros(2, 8), torch.ones(2, 8))
    assert dec.gru_steps == 3 and out.shape == (2, 10, 3)
