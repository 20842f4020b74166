"""A small learned classifier of lidar clusters: person, trolley or static clutter.

A multilayer perceptron (two hidden layers) over the geometric features of
:func:`rugslam.objects.detection.clusters.cluster_features`, standardised with the training
set's mean and std. Trained by ``tools/train_cluster_classifier.py`` on sim03..sim07 only.

Weights ship inside the package as a state_dict of tensors (``cluster_classifier.pt``,
loaded with ``torch.load(weights_only=True)``, no pickled code) beside a JSON file with the
feature names, their normalisation, the class names and the box size prior of each class.
Inference runs in numpy on the loaded tensors: a few hundred clusters per sweep need three
small matrix products, cheaper than a torch call.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.io.weights import meta_path, read_weights
from rugslam.objects.detection.clusters import FEATURE_NAMES

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "cluster_classifier.pt"
#: Output classes, in the network's output order.
CLASS_NAMES = ("person", "trolley", "clutter")
HIDDEN = 64


class ClassifierWeightsError(RugslamError):
    """The cluster classifier's weights are missing, unreadable or do not fit the network."""


def build_network(n_features: int, hidden: int = HIDDEN, n_classes: int = len(CLASS_NAMES)):
    """The torch MLP (features -> hidden -> hidden -> class logits)."""
    from torch import nn

    return nn.Sequential(
        nn.Linear(n_features, hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        nn.Linear(hidden, n_classes),
    )


@dataclass
class ClusterClassifier:
    """The trained network as numpy arrays plus its normalisation and class size priors."""

    layers: list[tuple[np.ndarray, np.ndarray]]  # (W (out, in), b (out,)) per linear layer
    mean: np.ndarray  # (F,) feature means
    std: np.ndarray  # (F,) feature stds
    class_names: tuple[str, ...]
    size_prior: dict[str, np.ndarray]  # class -> (3,) m, typical length >= width, height

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """(C, K) class probabilities of clusters' features (C, F)."""
        x = (np.asarray(features, np.float64) - self.mean) / self.std
        for k, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            if k < len(self.layers) - 1:
                x = np.maximum(x, 0.0)
        x = x - x.max(axis=1, keepdims=True)
        e = np.exp(x)
        return e / e.sum(axis=1, keepdims=True)


def load_classifier(path: str | Path | None = None) -> ClusterClassifier:
    """Load weights (default: the shipped ones); any problem is one ClassifierWeightsError line."""
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    meta_file = meta_path(path)
    state, meta = read_weights(path, ClassifierWeightsError, "cluster classifier")
    try:
        names = tuple(meta["feature_names"])
        mean, std = np.asarray(meta["mean"], float), np.asarray(meta["std"], float)
        classes = tuple(meta["class_names"])
        prior = {k: np.asarray(v, float) for k, v in meta["size_prior"].items()}
    except (ValueError, KeyError, TypeError) as exc:
        raise ClassifierWeightsError(f"{meta_file}: malformed ({type(exc).__name__}: {exc})") from None
    if names != FEATURE_NAMES or classes != CLASS_NAMES:
        raise ClassifierWeightsError(
            f"{meta_file}: trained for other features or classes than this rugslam's"
        )
    try:
        keys = sorted({k.rsplit(".", 1)[0] for k in state}, key=lambda k: int(k))
        layers = [(state[f"{k}.weight"].double().numpy(), state[f"{k}.bias"].double().numpy()) for k in keys]
    except (KeyError, ValueError, AttributeError, TypeError) as exc:
        raise ClassifierWeightsError(f"{path}: unexpected tensors ({type(exc).__name__}: {exc})") from None
    shapes_ok = (
        len(layers) >= 1
        and layers[0][0].shape[1] == len(names) == len(mean) == len(std)
        and layers[-1][0].shape[0] == len(classes)
        and all(a[0].shape[0] == b[0].shape[1] for a, b in zip(layers, layers[1:], strict=False))
    )
    if not shapes_ok:
        raise ClassifierWeightsError(
            f"{path}: tensor shapes do not fit {len(names)} features and {len(classes)} classes"
        )
    return ClusterClassifier(layers, mean, np.where(std > 0, std, 1.0), classes, prior)
