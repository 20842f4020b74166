"""Range images for free space: the fast spherical projection and the votes of held sweeps."""

from __future__ import annotations

import numpy as np

from rugslam.mapping.visibility import FreeSpace, spherical


def test_spherical_angles_within_a_tenth_of_a_degree():
    d = np.random.default_rng(3).normal(size=(50000, 3)).astype(np.float32)
    az, el, rng = spherical(d[:, 0], d[:, 1], d[:, 2])
    true_az = np.arctan2(d[:, 1], d[:, 0])
    true_el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    assert np.degrees(np.abs(np.angle(np.exp(1j * (az - true_az))))).max() < 0.1
    assert np.degrees(np.abs(el - true_el)).max() < 0.1
    np.testing.assert_allclose(rng, np.linalg.norm(d, axis=1), rtol=1e-6)


def _patch(range_m: float) -> np.ndarray:
    """A 2 x 2 m patch of returns straight ahead (+x) of the origin at ``range_m``."""
    y, z = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41))
    return np.column_stack([np.full(y.size, range_m), y.ravel(), z.ravel()])


def test_votes_free_and_the_veto_of_a_far_sweep_that_saw_it():
    q = np.array([[10.0, 0.0, 0.0]])
    free = FreeSpace(1.0, capacity=8)
    seen = {2, 9}  # sweeps that saw something at q (2: the one being judged)
    for k in (0, 1, 2, 3, 4, 9):
        free.add(k, _patch(10.0 if k in seen else 20.0), np.zeros(3), stamp_ns=k * 100_000_000)
    n, veto = free.votes(q, 2, 0.3, 0.01, veto_s=0.45)
    assert n.tolist() == [4] and veto.tolist() == [True]  # sweep 9, 0.7 s later, saw it: static
    n, veto = free.votes(q, 2, 0.3, 0.01, veto_s=0.0)
    assert n.tolist() == [4] and veto.tolist() == [False]  # the veto off
    n, veto = free.votes(q, 2, 0.3, 0.01, veto_s=1.0)
    assert veto.tolist() == [False]  # nothing that far in time saw it
    n, veto = free.votes(q, 2, 0.3, 0.01, veto_s=0.45, newest=3)
    assert n.tolist() == [3] and veto.tolist() == [False]  # sweeps 4 and 9 are past `newest`
    # the veto asked only where enough sweeps saw through: 4 did here, so it stands at 4, not at 5
    assert free.votes(q, 2, 0.3, 0.01, veto_s=0.45, veto_min_free=4)[1].tolist() == [True]
    n, veto = free.votes(q, 2, 0.3, 0.01, veto_s=0.45, veto_min_free=5)
    assert n.tolist() == [4] and veto.tolist() == [False]
    free.drop_before(3)
    assert sorted(free.sweeps.tolist()) == [3, 4, 9]
    assert free.free_counts(q, 2, 0.3, 0.01).tolist() == [2]


def test_min_3x3_is_scipys_minimum_filter():
    """The range images' dilation: the same values as scipy's filter (rows clamped, columns
    wrapping), on images with empty (inf) pixels, edges and a single column or row."""
    from scipy.ndimage import minimum_filter

    from rugslam.mapping.visibility import min_3x3

    rng = np.random.default_rng(3)
    for shape in ((181, 360), (5, 7), (1, 9), (4, 1)):
        image = rng.uniform(0.5, 80.0, shape).astype(np.float32)
        image[rng.random(shape) < 0.3] = np.inf
        want = minimum_filter(image, size=3, mode=("nearest", "wrap"))
        np.testing.assert_array_equal(min_3x3(image), want)
