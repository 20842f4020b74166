"""The simulated world and sensors are what they claim: rugged terrain, the lidar's beam
pattern, meshes, actor geometry, motion derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import tiny_scenario

from rugslam.errors import ConfigError
from rugslam.sim.actors import PARTS
from rugslam.sim.lidar import beam_elevations
from rugslam.sim.meshes import cone, prism, sphere
from rugslam.sim.paths import random_profile
from rugslam.sim.rotations import body_rates, body_rates_dot, rot_zyx
from rugslam.sim.scenario import Scenario, load_scenario, scenario_names, scenario_yaml
from rugslam.sim.simulator import build, stream
from rugslam.sim.terrain import Terrain

SIM_SCENARIOS = [f"sim{i:02d}" for i in range(8)]


def test_shipped_scenarios_load_and_round_trip(tmp_path):
    assert set(SIM_SCENARIOS + ["demo"]) <= set(scenario_names())
    for name in SIM_SCENARIOS + ["demo"]:
        scenario = load_scenario(name)
        assert scenario.name == name
        path = tmp_path / f"{name}.yaml"
        path.write_text(scenario_yaml(scenario))
        assert load_scenario(path) == scenario
    # the paper's three test pieces total 3655 frames at 10 Hz
    assert sum(load_scenario(n).duration_s for n in ("sim00", "sim01", "sim02")) == pytest.approx(365.5)
    assert 10 <= load_scenario("demo").duration_s <= 15


def test_unknown_scenario_and_bad_file_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown scenario 'nope' \\(known: .*sim00"):
        load_scenario("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("terrain:\n  amplitude_m: -1\n")
    with pytest.raises(ConfigError, match="terrain.amplitude_m"):
        load_scenario(bad)
    bad.write_text("sensors: nosuchrig\n")
    with pytest.raises(ConfigError, match="unknown sensor rig 'nosuchrig'"):
        load_scenario(bad)


@pytest.mark.parametrize("name", SIM_SCENARIOS)
def test_terrain_is_rugged(name):
    scenario = load_scenario(name)
    terrain = Terrain(scenario.terrain, stream(scenario.seed, "terrain"))
    assert terrain.max_slope_deg >= 20.0


def test_mesh_samples_the_analytic_height():
    scenario = tiny_scenario()
    terrain = Terrain(scenario.terrain, stream(scenario.seed, "terrain"))
    vertices, _ = terrain.mesh()
    pick = np.random.default_rng(0).integers(0, len(vertices), 500)
    assert np.allclose(terrain.height(vertices[pick, 0], vertices[pick, 1]), vertices[pick, 2], atol=1e-9)
    # between vertices the mesh is within a few cm of the analytic surface
    xy = np.random.default_rng(1).uniform(-30, 30, (300, 2))
    sim = build(scenario, duration_s=0.1)
    origins = np.c_[xy, np.full(len(xy), 50.0)]
    hits = sim.world.cast(origins, np.tile([0.0, 0.0, -1.0], (len(xy), 1)))
    ground = hits.semantic == 72
    assert ground.sum() > 100
    z_mesh = 50.0 - hits.distance[ground]
    assert np.abs(z_mesh - terrain.height(xy[ground, 0], xy[ground, 1])).max() < 0.05
    # surface_height (where actors stand) is the mesh itself, to float32 precision
    assert np.abs(z_mesh - terrain.surface_height(xy[ground, 0], xy[ground, 1])).max() < 1e-4


def test_lidar_has_80_rings_denser_at_the_horizon():
    spec = load_scenario("sim00").sensors.lidar
    el = np.degrees(beam_elevations(spec))
    assert len(el) == 80 and np.all(np.diff(el) > 0)
    assert el.min() == pytest.approx(-25.0) and el.max() == pytest.approx(15.0)
    spacing = np.diff(el)
    near = np.argmin(np.abs(el[:-1] + el[1:]) / 2)  # gap that straddles the horizon
    assert spacing[near] < 0.5 * spacing[0] and spacing[near] < 0.5 * spacing[-1]


def test_meshes_are_closed_where_they_should_be():
    for vertices, triangles in (prism(8), cone(10), sphere(1)):
        assert triangles.max() < len(vertices)
    v, f = sphere(1)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0) and len(f) == 80
    # every edge of the sphere is shared by exactly two faces
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)


def test_actor_parts_span_exactly_the_box():
    for parts in PARTS.values():
        assert np.allclose(parts[:, 0].min(axis=0), [-0.5, -0.5, 0.0])
        assert np.allclose(parts[:, 1].max(axis=0), [0.5, 0.5, 1.0])


def test_speed_profile_distance_is_the_integral_of_speed():
    profile = random_profile(np.random.default_rng(4), 40.0, (0.5, 1.5), (2.0, 5.0), 0.3, (1.0, 3.0), 1.0)
    t = np.linspace(-1.0, 42.0, 43001)
    assert np.abs(np.gradient(profile.distance(t), t) - profile.speed(t)).max() < 1e-4
    assert profile.speed(np.array([0.0]))[0] == 0.0 and np.any(profile.speeds == 0.0)  # starts at rest, stops


def test_euler_rates_match_finite_differences():
    t = np.linspace(0, 3, 200)
    rpy = np.stack([0.3 * np.sin(2 * t), 0.2 * np.cos(3 * t), 1.5 * t + 0.4 * np.sin(t)], axis=1)
    d1 = np.stack([0.6 * np.cos(2 * t), -0.6 * np.sin(3 * t), 1.5 + 0.4 * np.cos(t)], axis=1)
    d2 = np.stack([-1.2 * np.sin(2 * t), -1.8 * np.cos(3 * t), -0.4 * np.sin(t)], axis=1)
    h = 1e-6
    R = rot_zyx(rpy)
    R_next = rot_zyx(rpy + h * d1 + 0.5 * h**2 * d2)
    skew = np.einsum("nji,njk->nik", R, R_next - R) / h  # R^T dR/dt = [w]x
    w = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    assert np.abs(w - body_rates(rpy, d1)).max() < 1e-5
    w_next = body_rates(rpy + h * d1, d1 + h * d2)
    assert np.abs((w_next - body_rates(rpy, d1)) / h - body_rates_dot(rpy, d1, d2)).max() < 1e-4


def test_robot_derivatives_are_consistent():
    sim = build(tiny_scenario(duration_s=3.0), duration_s=3.0)
    t = np.linspace(0.5, 2.5, 50)
    h = 1e-5
    state, ahead = sim.robot.state(t), sim.robot.state(t + h)
    assert np.abs((ahead.position - state.position) / h - state.velocity).max() < 1e-3
    assert np.abs((ahead.velocity - state.velocity) / h - state.acceleration).max() < 1e-2
    # the robot drives on the terrain, follows actor 1 and is really moving
    ground = sim.terrain.height(state.position[:, 0], state.position[:, 1])
    assert np.abs(state.position[:, 2] - ground - sim.scenario.robot.base_height_m).max() < 0.3
    leader, _ = sim.actors.boxes(t)
    gap = np.linalg.norm(leader[:, 0, :2] - state.position[:, :2], axis=1)
    assert np.all(gap < sim.scenario.robot.follow_distance_m + 0.5) and np.all(gap > 1.0)
    assert np.linalg.norm(state.velocity, axis=1).max() > 0.5


def test_route_too_short_is_a_config_error():
    scenario = tiny_scenario()
    scenario = Scenario.model_validate({**scenario.model_dump(), "duration_s": 200.0})
    with pytest.raises(ConfigError, match="route_length_m"):
        build(scenario)
