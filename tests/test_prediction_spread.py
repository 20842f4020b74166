"""Best-of-K's spread candidates (spread.py): the order, the fit, the model card round trip."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from prediction_tracks import walker_windows

from rugslam.config import PredictionConfig
from rugslam.objects.prediction.io import load_model, save_model
from rugslam.objects.prediction.predictor import Predictor
from rugslam.objects.prediction.spread import Spread, spread_candidates
from rugslam.objects.prediction.train import train

HZ = 5.0
SMALL = PredictionConfig(
    past_steps=6, future_steps=8, hz=HZ, feature_size=16, hidden_size=32, stage1_epochs=6, stage2_epochs=2
)


def line_futures(ends_x: list[float]) -> np.ndarray:
    """(1, M, 4, 2) straight futures from the origin to (x, 0), one per end."""
    t = np.linspace(0.25, 1.0, 4)[:, None]
    return np.stack([t * np.array([x, 0.0]) for x in ends_x])[None]


def test_first_is_the_selected_future_then_the_farthest_end_within_the_pool():
    first = line_futures([0.0])[:, 0]
    memories = line_futures([0.1, 0.2, 5.0, -3.0, 9.0])  # most similar first
    # ratio 1: candidate j+1 from the j most similar, so the similarity order is kept
    out = spread_candidates(first, memories, 4, 1.0)
    assert np.array_equal(out[0, 0], first[0])
    assert np.allclose(out[0, 1:], memories[0, :3])
    # ratio 2: candidate 2 from the 3 most similar (5.0 farthest from 0), candidate 3 from 5 (9.0 from both)
    out = spread_candidates(first, memories, 3, 2.0)
    assert np.allclose(out[0, 1:, -1, 0], [5.0, 9.0])
    # nested: the first 3 of 5 are the spread set of 3
    assert np.allclose(spread_candidates(first, memories, 5, 2.0)[:, :3], out)
    with pytest.raises(ValueError, match="at least 4 memories"):
        spread_candidates(first, memories[:, :3], 5, 2.0)


def test_a_memory_is_never_taken_twice():
    rng = np.random.default_rng(1)
    memories = rng.normal(0, 1, (7, 12, 4, 2))
    out = spread_candidates(memories[:, 0] * 0, memories, 10, 1.5)
    for row in range(7):
        ends = {tuple(np.round(e, 9)) for e in out[row, 1:, -1]}
        assert len(ends) == 9


def test_memories_read_grow_with_the_ratio():
    assert Spread().memories_read(5) == 5  # off: the paper's K
    assert Spread(True, 1.0).memories_read(5) == 4  # the selected future and the 4 most similar
    assert Spread(True, 3.0).memories_read(5) == 14
    assert Spread(True, 2.5).memories_read(20) == 49


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    windows = walker_windows(tmp_path_factory.mktemp("tracks"), 6, 8)
    return train(windows, HZ, SMALL, seed=2, max_minutes=1.0), windows


def test_fitted_spread_is_no_worse_than_the_k_most_similar_on_held_out_tracks(trained):
    model, _ = trained
    log = model.card.training
    assert sum(log["spread_ade_fde_m"]) <= sum(log["spread_off_ade_fde_m"])
    assert model.card.spread.enabled == (log["spread_ade_fde_m"] != log["spread_off_ade_fde_m"])


def test_predictor_leads_with_the_selected_future_and_keeps_the_k1_prediction(trained):
    model, windows = trained
    spread = Predictor(model, spread=Spread(True, 3.0)).predict_windows(windows.past[:50], 5)
    off = Predictor(model, spread=Spread()).predict_windows(windows.past[:50], 5)
    assert np.array_equal(spread.selected, off.selected)  # the selection reads the same 5 memories
    assert np.array_equal(spread.nearest, off.candidates)
    assert np.array_equal(spread.candidates[:, 0], spread.selected)
    assert spread.candidates.shape == off.candidates.shape
    # the config can turn it off for a model that has one
    cfg = SMALL.model_copy(update={"candidate_spread": False})
    assert not Predictor.for_model(model, cfg).spread.enabled


def test_spread_round_trips_and_old_cards_load_without_it(trained, tmp_path):
    model, _ = trained
    card = dataclasses.replace(model.card, spread=Spread(True, 2.5))
    folder = save_model(dataclasses.replace(model, card=card), tmp_path / "m")
    assert load_model(folder).card.spread == Spread(True, 2.5)
    raw = json.loads((folder / "model.json").read_text())
    del raw["spread"]  # a model saved before the spread existed
    (folder / "model.json").write_text(json.dumps(raw))
    assert load_model(folder).card.spread == Spread()
