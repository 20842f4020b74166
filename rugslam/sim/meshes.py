"""Unit mesh templates (prism, cone, sphere) and stamping many copies of one at once.

A template is (vertices (V, 3), triangles (F, 3)). :func:`instances` scales, turns (about +z)
and moves N copies in one vectorised step and returns, per triangle, which copy it belongs to,
so a ray hit's primitive id tells the object it hit.
"""

from __future__ import annotations

import numpy as np

Mesh = tuple[np.ndarray, np.ndarray]


def prism(sides: int = 8) -> Mesh:
    """Unit cylinder as a prism: radius 1, z from 0 to 1, with a top cap (the bottom is buried)."""
    a = 2 * np.pi * np.arange(sides) / sides
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    vertices = np.concatenate([np.c_[ring, np.zeros(sides)], np.c_[ring, np.ones(sides)], [[0.0, 0.0, 1.0]]])
    i = np.arange(sides)
    j = (i + 1) % sides
    walls = np.concatenate([np.stack([i, j, j + sides], 1), np.stack([i, j + sides, i + sides], 1)])
    cap = np.stack([i + sides, j + sides, np.full(sides, 2 * sides)], 1)
    return vertices, np.concatenate([walls, cap])


def cone(sides: int = 10) -> Mesh:
    """Unit cone: base radius 1 at z = 0, apex at z = 1, with a base cap."""
    a = 2 * np.pi * np.arange(sides) / sides
    vertices = np.concatenate(
        [np.stack([np.cos(a), np.sin(a), np.zeros(sides)], 1), [[0, 0, 1.0], [0, 0, 0.0]]]
    )
    i = np.arange(sides)
    j = (i + 1) % sides
    side = np.stack([i, j, np.full(sides, sides)], 1)
    base = np.stack([j, i, np.full(sides, sides + 1)], 1)
    return vertices, np.concatenate([side, base])


def sphere(subdivisions: int = 1) -> Mesh:
    """Unit icosphere centred on the origin (20 * 4^subdivisions faces)."""
    t = (1 + 5**0.5) / 2
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64,
    )  # fmt: skip
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
    )  # fmt: skip
    vertices = list(v / np.linalg.norm(v, axis=1, keepdims=True))
    for _ in range(subdivisions):
        midpoint: dict[tuple[int, int], int] = {}
        faces = []
        for a, b, c in f:
            ab, bc, ca = (_midpoint(vertices, midpoint, i, j) for i, j in ((a, b), (b, c), (c, a)))
            faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        f = np.array(faces)
    return np.array(vertices), f


def _midpoint(vertices: list[np.ndarray], cache: dict[tuple[int, int], int], a: int, b: int) -> int:
    """Index of the unit-sphere point between vertices a and b, adding it once."""
    key = (min(a, b), max(a, b))
    if key not in cache:
        m = vertices[a] + vertices[b]
        vertices.append(m / np.linalg.norm(m))
        cache[key] = len(vertices) - 1
    return cache[key]


def instances(
    template: Mesh,
    scale: np.ndarray,
    yaw: np.ndarray,
    translation: np.ndarray,
    jitter: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N copies of ``template``: scaled (N, 3), turned by yaw (N,) rad, moved (N, 3) metres.

    ``jitter`` (N, V) optionally scales each copy's vertices radially (irregular rocks).
    Returns vertices (N*V, 3), triangles (N*F, 3) and the copy index of each triangle (N*F,).
    """
    v, f = template
    n = len(scale)
    local = np.broadcast_to(v, (n, *v.shape)) * np.asarray(scale)[:, None, :]
    if jitter is not None:
        local = local * jitter[:, :, None]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    turned = np.stack(
        [c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1], local[..., 2]], -1
    )
    vertices = (turned + np.asarray(translation)[:, None, :]).reshape(-1, 3)
    triangles = (f[None, :, :] + (np.arange(n) * len(v))[:, None, None]).reshape(-1, 3)
    return vertices, triangles, np.repeat(np.arange(n), len(f))
