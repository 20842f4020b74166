"""Saving and loading trained models: state dicts + memory tensors + a JSON card.

A model folder holds ``weights.pt`` (tensors only, read with ``weights_only=True``, so no
pickled code runs on load) and ``model.json`` (shape, rate, Kalman noise, training log).
Models load on the CPU.

The package ships one model (``shipped_model_dir``): MANTRA trained on the simulator's
sim03..sim07 actors (3D, 10 Hz, 2 s past, 4 s future), made by
``tools/train_shipped_prediction.py``; it is what ``rugslam map`` predicts with by default
(``prediction.model_dir: shipped``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch

from rugslam.io.files import atomic_path
from rugslam.objects.prediction.mantra import Mantra, MantraSpec
from rugslam.objects.prediction.predictor import ModelCard, PredictionError, PredictionModel, Selection
from rugslam.objects.prediction.spread import Spread

#: The shipped model's folder inside the package (package data, see pyproject.toml).
SHIPPED_MODEL = Path(__file__).resolve().parent / "models" / "sim_mantra"
WEIGHTS = "weights.pt"
CARD = "model.json"
FORMAT_VERSION = 2


def save_model(model: PredictionModel, folder: str | Path) -> Path:
    """Write ``model`` to ``folder`` atomically (an existing folder is replaced)."""
    folder = Path(folder)
    blob = {
        "state_dict": model.net.state_dict(),
        "memory_keys": model.net.memory.keys.contiguous(),
        "memory_values": model.net.memory.values.contiguous(),
    }
    card = {"format_version": FORMAT_VERSION, **dataclasses.asdict(model.card)}
    with atomic_path(folder) as tmp:
        tmp.mkdir()
        torch.save(blob, tmp / WEIGHTS)
        (tmp / CARD).write_text(json.dumps(card, indent=2) + "\n")
    return folder


def load_model(folder: str | Path) -> PredictionModel:
    """Read a model folder written by ``save_model`` onto the CPU."""
    folder = Path(folder)
    if not (folder / CARD).is_file() or not (folder / WEIGHTS).is_file():
        raise PredictionError(f"{folder}: not a prediction model folder (needs {CARD} and {WEIGHTS})")
    try:
        raw = json.loads((folder / CARD).read_text())
        if raw.pop("format_version", None) != FORMAT_VERSION:
            raise PredictionError(f"{folder / CARD}: unsupported model format")
        parts = {"spec": MantraSpec(**raw["spec"]), "selection": Selection(**raw["selection"])}
        # models written before the spread existed give the K most similar memories, as they did
        card = ModelCard(**{**raw, **parts, "spread": Spread(**raw.get("spread", {}))})
        blob = torch.load(folder / WEIGHTS, map_location="cpu", weights_only=True)
        net = Mantra(card.spec)
        net.load_state_dict(blob["state_dict"])
    except (json.JSONDecodeError, TypeError, KeyError, RuntimeError) as exc:
        raise PredictionError(f"{folder}: unreadable model ({type(exc).__name__}: {exc})") from exc
    net.memory.keys, net.memory.values = blob["memory_keys"], blob["memory_values"]
    net.eval()
    return PredictionModel(net, card)


def shipped_model_dir() -> Path:
    """Folder of the model shipped with the package (trained on sim03..sim07, see above)."""
    if not (SHIPPED_MODEL / CARD).is_file():
        raise PredictionError(f"the shipped prediction model is missing from the package ({SHIPPED_MODEL})")
    return SHIPPED_MODEL


def load_shipped_model() -> PredictionModel:
    """The shipped model, loaded (a fresh copy each call: online memory writing changes it)."""
    return load_model(shipped_model_dir())
