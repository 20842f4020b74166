"""A small learned classifier of lidar clusters: person, trolley or static clutter.

A multilayer perceptron (two hidden layers) over the geometric features of
:func:`rugslam.objects.detection.clusters.cluster_features`, standardised with the training
set's mean and std. Optionally (the weights say so) it also sees the cluster's points, as a
PointNet does (Qi et al. 2017): a per-point MLP shared by all points of a cluster (its points
from :func:`~rugslam.objects.detection.clusters.cluster_point_sets`, in the box frame), a max
over the points, and that vector beside the geometric features into the MLP. Trained by
``tools/train_cluster_classifier.py`` on sim03..sim07 (and their crowd variants) only.

Weights ship inside the package as a state_dict of tensors (``cluster_classifier.pt``,
loaded with ``torch.load(weights_only=True)``, no pickled code) beside a JSON file with the
feature names, their normalisation, the class names and the box size prior of each class.
Inference runs in numpy on the loaded tensors: a few hundred clusters per sweep need three
small matrix products, cheaper than a torch call.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.io.weights import meta_path, read_weights
from rugslam.objects.detection.clusters import FEATURE_NAMES

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "cluster_classifier.pt"
#: The shipped weights of each ``detection.classifier`` kind.
SHIPPED_WEIGHTS = {"mlp": DEFAULT_WEIGHTS, "pointnet": WEIGHTS_DIR / "cluster_pointnet.pt"}
#: Operating score of weights whose JSON names none (0..1).
DEFAULT_MIN_SCORE = 0.5
#: Output classes, in the network's output order.
CLASS_NAMES = ("person", "trolley", "clutter")
HIDDEN = 64
#: Widths of the per-point MLP of the point-set classifier, and the coordinates it sees per point.
POINT_WIDTHS = (32, 64)
POINT_DIMS = 3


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


def build_point_network(
    n_features: int,
    point_widths: tuple[int, ...] = POINT_WIDTHS,
    hidden: int = HIDDEN,
    n_classes: int = len(CLASS_NAMES),
):
    """The torch PointNet-style network: ``forward(features (B, F), points (B, P, 3))`` -> logits."""
    from torch import nn

    class PointSetNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            layers, width = [], POINT_DIMS
            for w in point_widths:
                layers += [nn.Linear(width, w), nn.ReLU()]
                width = w
            self.point = nn.Sequential(*layers)
            self.head = build_network(n_features + width, hidden, n_classes)

        def forward(self, features, points):
            import torch

            pooled = self.point(points).amax(dim=1)
            return self.head(torch.cat([features, pooled], dim=1))

    return PointSetNet()


def _relu_layers(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], last_relu: bool) -> np.ndarray:
    for k, (w, b) in enumerate(layers):
        x = x @ w.T + b
        if last_relu or k < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x


@dataclass
class ClusterClassifier:
    """The trained network as numpy arrays plus its normalisation and class size priors."""

    layers: list[tuple[np.ndarray, np.ndarray]]  # (W (out, in), b (out,)) per linear layer
    mean: np.ndarray  # (F,) feature means
    std: np.ndarray  # (F,) feature stds
    class_names: tuple[str, ...]
    size_prior: dict[str, np.ndarray]  # class -> (3,) m, typical length >= width, height
    #: the shared per-point MLP (float32, ReLU after each layer); empty: features only
    point_layers: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    n_points: int = 0  # points per cluster the point MLP sees (cluster_point_sets)
    #: least probability of a reported detection these weights were tuned for (0..1), used
    #: where ``detection.min_score`` is null; chosen on a held-out training scenario
    min_score: float = DEFAULT_MIN_SCORE

    @property
    def needs_points(self) -> bool:
        return bool(self.point_layers)

    def predict_proba(self, features: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
        """(C, K) class probabilities of clusters' features (C, F) and, if it sees points, (C, P, 3)."""
        x = (np.asarray(features, np.float64) - self.mean) / self.std
        if self.point_layers:
            if points is None:
                raise ValueError("this classifier needs each cluster's points")
            c, p, d = points.shape
            # float32: the per-point products are most of the cost, and need no more precision
            q = _relu_layers(np.asarray(points, np.float32).reshape(c * p, d), self.point_layers, True)
            x = np.concatenate([x, q.reshape(c, p, -1).max(axis=1, initial=0.0)], axis=1)
        x = _relu_layers(x, self.layers, False)
        x = x - x.max(axis=1, keepdims=True)
        e = np.exp(x)
        return e / e.sum(axis=1, keepdims=True)


def _linear_layers(state: dict, prefix: str, dtype) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) of the linear layers ``PREFIXk.weight`` / ``PREFIXk.bias`` in the order of k."""
    names = {k[len(prefix) :].rsplit(".", 1)[0] for k in state if k.startswith(prefix)}
    keys = sorted((n for n in names if n.isdigit()), key=int)
    return [
        (state[f"{prefix}{k}.weight"].numpy().astype(dtype), state[f"{prefix}{k}.bias"].numpy().astype(dtype))
        for k in keys
    ]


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
        min_score = float(meta.get("min_score", DEFAULT_MIN_SCORE))
    except (ValueError, KeyError, TypeError) as exc:
        raise ClassifierWeightsError(f"{meta_file}: malformed ({type(exc).__name__}: {exc})") from None
    if names != FEATURE_NAMES or classes != CLASS_NAMES:
        raise ClassifierWeightsError(
            f"{meta_file}: trained for other features or classes than this rugslam's"
        )
    sees_points = meta.get("kind") == "pointnet"
    try:
        n_points = int(meta["n_points"]) if sees_points else 0
        point_layers = _linear_layers(state, "point.", np.float32) if sees_points else []
        layers = _linear_layers(state, "head." if sees_points else "", np.float64)
    except (KeyError, ValueError, AttributeError, TypeError) as exc:
        raise ClassifierWeightsError(f"{path}: unexpected tensors ({type(exc).__name__}: {exc})") from None
    pooled = point_layers[-1][0].shape[0] if point_layers else 0
    chain = point_layers + layers
    shapes_ok = (
        len(layers) >= 1
        and (not sees_points or (len(point_layers) >= 1 and point_layers[0][0].shape[1] == POINT_DIMS))
        and (not sees_points or n_points >= 1)
        and layers[0][0].shape[1] == len(names) + pooled
        and len(names) == len(mean) == len(std)
        and layers[-1][0].shape[0] == len(classes)
        and all(a[0].shape[0] == b[0].shape[1] for a, b in zip(point_layers, point_layers[1:], strict=False))
        and all(a[0].shape[0] == b[0].shape[1] for a, b in zip(layers, layers[1:], strict=False))
        and len(chain) == len(state) // 2
    )
    if not shapes_ok:
        raise ClassifierWeightsError(
            f"{path}: tensor shapes do not fit {len(names)} features and {len(classes)} classes"
        )
    if not 0.0 <= min_score <= 1.0:
        raise ClassifierWeightsError(f"{meta_file}: min_score {min_score} is not in 0..1")
    return ClusterClassifier(
        layers, mean, np.where(std > 0, std, 1.0), classes, prior, point_layers, n_points, min_score
    )
