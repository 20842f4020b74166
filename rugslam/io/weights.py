"""Trained weights shipped in the package: a torch state_dict beside a JSON of its metadata.

The state_dict holds tensors only (``torch.load(weights_only=True)``: no pickled code runs);
the JSON (``NAME.json`` beside ``NAME.pt``) says what the tensors are for (features, classes,
sizes, how they were trained). Both are written atomically; reading either badly is one line of
the caller's error class, so a run refuses a broken file before it reads any bag.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

from rugslam.errors import RugslamError
from rugslam.io.files import atomic_write_bytes, atomic_write_text


def meta_path(weights: Path) -> Path:
    """The JSON beside a weights file."""
    return Path(weights).with_suffix(".json")


def save_weights(net: Any, meta: dict, path: str | Path) -> None:
    """Write a network's state_dict (on the CPU) and its JSON beside it, each atomically."""
    import torch

    path = Path(path)
    buf = io.BytesIO()
    torch.save({k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}, buf)
    atomic_write_bytes(path, buf.getvalue())
    atomic_write_text(meta_path(path), json.dumps(meta, indent=1) + "\n")


def read_weights(path: Path, error: type[RugslamError], what: str) -> tuple[dict, dict]:
    """(state_dict, JSON metadata) of ``path``; a missing, unreadable or non-JSON file raises
    ``error`` with one line (``what`` names the model in the not-found message)."""
    import torch

    meta_file = meta_path(path)
    for f in (path, meta_file):
        if not f.is_file():
            raise error(f"{what} file not found: {f}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds on a truncated or foreign file
        raise error(f"{path}: not a readable weights file ({type(exc).__name__})") from None
    try:
        meta = json.loads(meta_file.read_text())
    except (ValueError, OSError) as exc:
        raise error(f"{meta_file}: malformed ({type(exc).__name__}: {exc})") from None
    return state, meta
