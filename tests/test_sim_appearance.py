"""The actors' per-part colours: deterministic per seed, seen by the camera only."""

from __future__ import annotations

import numpy as np
from sim_helpers import tiny_scenario

import rugslam.sim.simulator as simulator
from rugslam.sim.appearance import actor_colours
from rugslam.sim.simulator import build, stream


def test_colours_are_deterministic_per_seed_and_vary_between_actors():
    a = build(tiny_scenario(seed=3), duration_s=0.2)
    b = build(tiny_scenario(seed=3), duration_s=0.2)
    c = build(tiny_scenario(seed=4), duration_s=0.2)
    assert np.array_equal(a.camera.actor_colours, b.camera.actor_colours)
    assert not np.array_equal(a.camera.actor_colours, c.camera.actor_colours)
    colours = a.camera.actor_colours
    assert colours.shape == (len(a.actors), 3, 3) and colours.min() >= 0 and colours.max() <= 1
    # no two actors dressed alike; another variant stream of the same seed redresses them
    assert len({tuple(np.round(c.ravel(), 4)) for c in colours}) == len(a.actors)
    other = actor_colours(a.actors.actors, stream(3, "appearance", 1))
    assert not np.allclose(other, colours)


def test_colours_change_actor_pixels_only_and_not_the_lidar(monkeypatch):
    t = 0.3
    plain = build(tiny_scenario(seed=3), duration_s=0.5)
    grey_colours = lambda actors, rng: np.full((len(actors), 3, 3), 0.5, np.float32)  # noqa: E731
    monkeypatch.setattr(simulator, "actor_colours", grey_colours)
    grey = build(tiny_scenario(seed=3), duration_s=0.5)
    a = plain.camera.render(plain.world, plain.actors, plain.robot, t, 0)
    b = grey.camera.render(grey.world, grey.actors, grey.robot, t, 0)
    assert np.array_equal(a.actor, b.actor) and (a.actor >= 0).sum() > 50
    background = a.actor < 0
    assert np.array_equal(a.image.data[background], b.image.data[background])
    assert not np.array_equal(a.image.data[~background], b.image.data[~background])
    scans = [s.lidar.scan(s.world, s.actors, s.robot, t, 0, stream(3, "lidar", 0)) for s in (plain, grey)]
    assert np.array_equal(scans[0].sweep.xyz, scans[1].sweep.xyz)
    assert np.array_equal(scans[0].actor, scans[1].actor) and (scans[0].actor >= 0).any()


def test_intersection_names_the_part_hit():
    sim = build(tiny_scenario(seed=3), duration_s=0.2)
    centres, yaws = sim.actors.boxes(np.array([0.0]))
    person = 0  # actor 1 is a pedestrian
    height = sim.actors.actors[person].size[2]
    c, s = np.cos(yaws[0, person]), np.sin(yaws[0, person])
    origin = centres[0, person] + 5.0 * np.array([c, s, 0.0])  # 5 m ahead of it, looking back
    # legs (z 0..0.5 of the height), torso (0.5..0.84), head (0.84..1.0), from the box centre
    targets = [centres[0, person] + [0, 0, (f - 0.5) * height] for f in (0.25, 0.67, 0.92)]
    dirs = np.array([(p - origin) / np.linalg.norm(p - origin) for p in targets])
    hits = sim.actors.intersect(origin[None], dirs[None], centres, yaws)
    assert hits.index.tolist() == [person] * 3
    assert hits.part.tolist() == [0, 1, 2]
