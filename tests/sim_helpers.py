"""A small, fast scenario for the simulator tests (an 80 m world, a 320x240 camera)."""

from __future__ import annotations

from rugslam.sim.scenario import ActorsSpec, CameraSpec, LidarSpec, Scenario, TerrainSpec, load_scenario


def tiny_scenario(seed: int = 3, duration_s: float = 1.0, camera: bool = True, **lidar: float) -> Scenario:
    """The demo's rig on a small world; ``lidar`` overrides LidarSpec fields."""
    rig = load_scenario("demo").sensors.model_copy(deep=True)
    rig.camera = CameraSpec(enabled=camera, width=320, height=240, fx=190.0, fy=190.0, cx=159.5, cy=119.5)
    rig.lidar = LidarSpec(**lidar)
    return Scenario(
        name="tiny",
        seed=seed,
        duration_s=duration_s,
        terrain=TerrainSpec(size_m=80.0, ditches=2),
        actors=ActorsSpec(
            persons=3, trolleys=1, route_length_m=60.0, start_stretch_m=15.0, spread_m=(2.0, 6.0)
        ),
        sensors=rig,
    )
