"""Which sensors get column-angle timing: spinning lidars (a ring field, or discrete beams over
the full circle), not non-repetitive or sector sensors."""

from __future__ import annotations

import numpy as np

from rugslam.io.bag_reader import open_bag
from rugslam.io.frames import find_topics, iter_frames
from rugslam.slam.deskew import beam_share, covers_full_circle, looks_spinning
from rugslam.types import Sweep


def test_real_spinning_scan_without_ring_is_spinning(shared_data):
    xyz = np.fromfile(shared_data / "kitti_scans" / "000000.bin", np.float32).reshape(-1, 4)[:, :3]
    sweep = Sweep(0, xyz.astype(np.float64))
    assert covers_full_circle(sweep.xyz) and beam_share(sweep.xyz) > 0.55
    assert looks_spinning(sweep)


def test_real_non_repetitive_scan_is_not_spinning(shared_data):
    with open_bag(shared_data / "balm_lidar" / "bag") as bag:
        frame = next(iter_frames(bag, find_topics(bag).lidar, None))
    assert frame.sweep.ring is None and frame.sweep.time is None
    assert beam_share(frame.sweep.xyz) < 0.45
    assert not looks_spinning(frame.sweep)


def test_a_sector_sensor_is_not_spinning():
    rng = np.random.default_rng(0)
    azimuth = rng.uniform(-0.6, 0.6, 5000)  # a 70 degree field of view
    elevation = np.repeat(np.radians(np.linspace(-15, 15, 16)), 313)[:5000]
    xyz = 10 * np.column_stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    assert beam_share(xyz) > 0.99 and not covers_full_circle(xyz)
    assert not looks_spinning(Sweep(0, xyz))
    assert looks_spinning(Sweep(0, xyz, ring=np.zeros(5000, np.uint16)))  # the driver says it spins
