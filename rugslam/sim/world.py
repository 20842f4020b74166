"""The static world: terrain, trees, bushes, sparse plants and rocks in one ray-casting scene.

Each kind of object is one mesh (one geometry id) in an open3d ``RaycastingScene``; the
geometry id gives a hit's semantic class and the primitive (triangle) id, through a lookup
table, the object it belongs to. Objects are placed uniformly at random, but none closer than
``path_clearance_m`` to an actor's route, so walkers never pass through a trunk.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from rugslam._open3d import o3d
from rugslam.sim import meshes
from rugslam.sim.scenario import VegetationSpec
from rugslam.sim.terrain import HECTARE_M2, Terrain
from rugslam.types import SemanticClass

NO_HIT = -1


@dataclass
class StaticHits:
    """First hits of N rays with the static world."""

    distance: np.ndarray  # (N,) m along the (unit) ray, inf where nothing was hit
    semantic: np.ndarray  # (N,) SemanticClass id, 0 where nothing was hit
    obj: np.ndarray  # (N,) index of the object within its class (-1: none)
    normal: np.ndarray  # (N, 3) float32 unit face normal in map
    triangle: np.ndarray  # (N,) face index over all meshes (for per-face texture), -1 where nothing was hit
    texture: np.ndarray  # (N,) texture01 of the face hit (of id -1 where nothing was hit)


@dataclass
class _Layer:
    semantic: SemanticClass
    vertices: np.ndarray
    triangles: np.ndarray
    owner: np.ndarray  # object index of each triangle


class World:
    """Terrain plus vegetation, ready to cast rays against."""

    def __init__(
        self, terrain: Terrain, vegetation: VegetationSpec, rng: np.random.Generator, keep_out: np.ndarray
    ):
        """``keep_out`` (K, 2): route points that vegetation keeps ``path_clearance_m`` away from."""
        self.terrain = terrain
        self.vegetation = vegetation
        vertices, triangles = terrain.mesh()
        layers = [_Layer(SemanticClass.TERRAIN, vertices, triangles, np.zeros(len(triangles), np.int64))]
        layers += _plants(terrain, vegetation, rng, keep_out)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.objects_per_class: dict[SemanticClass, int] = {}
        semantic, offsets, owners = [], [], []
        for layer in (layer for layer in layers if len(layer.triangles)):
            gid = self.scene.add_triangles(
                o3d.core.Tensor(layer.vertices.astype(np.float32)),
                o3d.core.Tensor(layer.triangles.astype(np.uint32)),
            )
            if gid != len(semantic):
                raise RuntimeError("open3d assigned geometry ids out of order")
            semantic.append(int(layer.semantic))
            offsets.append(sum(len(o) for o in owners))
            owners.append(layer.owner)
            self.objects_per_class[layer.semantic] = (
                self.objects_per_class.get(layer.semantic, 0) + int(layer.owner.max()) + 1
            )
        # geometry id -> class; row = offset of geometry id + primitive id -> object within the class
        self._semantic = np.array(semantic + [0], np.int64)  # last entry: no hit
        self._offset = np.array(offsets + [0], np.int64)
        self._owner = np.concatenate(owners + [np.array([NO_HIT])])
        self.triangles = len(self._owner) - 1
        # per face row, the last one standing for no hit: class, and texture01 (of id -1 for no hit)
        self._row_semantic = np.repeat(self._semantic, [len(o) for o in owners] + [1])
        self._texture = texture01(np.r_[np.arange(self.triangles), NO_HIT])

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> StaticHits:
        """First hits of rays from ``origins`` (N, 3) along unit ``directions`` (N, 3), in map."""
        rays = np.empty((len(origins), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        result = self.scene.cast_rays(o3d.core.Tensor(rays))
        distance = result["t_hit"].numpy().astype(np.float64)
        hit = np.isfinite(distance)
        geometry = np.minimum(result["geometry_ids"].numpy(), len(self._offset) - 1)  # no hit: INVALID_ID
        row = np.where(hit, self._offset[geometry] + result["primitive_ids"].numpy(), len(self._owner) - 1)
        return StaticHits(
            distance=distance,
            semantic=self._row_semantic[row],
            obj=self._owner[row],
            normal=result["primitive_normals"].numpy(),
            triangle=np.where(hit, row, NO_HIT),
            texture=self._texture[row],
        )


def texture01(ids: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random value in [0, 1) per face id: the texture lidar and camera share."""
    x = (ids.astype(np.uint64) + np.uint64(0x9E3779B9)) * np.uint64(0x85EBCA6B)
    x ^= x >> np.uint64(13)
    x *= np.uint64(0xC2B2AE35)
    x ^= x >> np.uint64(16)
    return (x & np.uint64(0xFFFF)).astype(np.float64) / 65536.0


def _scatter(
    rng: np.random.Generator,
    terrain: Terrain,
    per_ha: float,
    radius: np.ndarray,
    clearance: float,
    keep_out: cKDTree,
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform positions (N, 2) for objects of ``radius`` (drawn, (M,)), away from the routes."""
    half = terrain.half_size_m
    n = rng.poisson(per_ha * terrain.spec.size_m**2 / HECTARE_M2)
    xy = rng.uniform(-half, half, (n, 2))
    r = radius(n)
    free = keep_out.query(xy)[0] > clearance + r
    return xy[free], np.flatnonzero(free)


def _plants(
    terrain: Terrain, spec: VegetationSpec, rng: np.random.Generator, keep_out: np.ndarray
) -> list[_Layer]:
    """Trunks, canopies, bushes, sparse plants and rocks as one layer per class."""
    tree = cKDTree(keep_out)
    half_pi = np.pi / 2

    def uniform(lo_hi: tuple[float, float]):
        return lambda n: rng.uniform(*lo_hi, n)

    # trees: trunk prisms with a cone (conifer) or ellipsoid (broadleaf) canopy
    xy, _ = _scatter(
        rng, terrain, spec.trees_per_ha, uniform(spec.trunk_radius_m), spec.path_clearance_m, tree
    )
    n = len(xy)
    ground = terrain.height(xy[:, 0], xy[:, 1])
    height = rng.uniform(*spec.tree_height_m, n)
    trunk_r = rng.uniform(*spec.trunk_radius_m, n)
    crown_r = rng.uniform(*spec.canopy_radius_m, n)
    conifer = rng.random(n) < spec.conifer_fraction
    yaw = rng.uniform(0, half_pi, n)
    buried = 0.5  # trunks start below the surface so a slope never shows a gap
    trunk_top = np.where(conifer, 0.5, 0.75) * height
    trunks = meshes.instances(
        meshes.prism(8), np.c_[trunk_r, trunk_r, trunk_top + buried], yaw, np.c_[xy, ground - buried]
    )
    cone_base = 0.3 * height
    cones = meshes.instances(
        meshes.cone(10),
        np.c_[crown_r, crown_r, height - cone_base][conifer],
        yaw[conifer],
        np.c_[xy, ground + cone_base][conifer],
    )
    crown_half = 0.3 * height
    balls = meshes.instances(
        meshes.sphere(1),
        np.c_[crown_r, crown_r, crown_half][~conifer],
        yaw[~conifer],
        np.c_[xy, ground + height - crown_half][~conifer],
    )
    canopy_owner = np.r_[np.flatnonzero(conifer)[cones[2]], np.flatnonzero(~conifer)[balls[2]]]
    canopies = _merge([cones, balls], canopy_owner)

    # bushes: squashed ellipsoids half sunk into the ground
    xy, _ = _scatter(
        rng, terrain, spec.bushes_per_ha, uniform(spec.bush_radius_m), spec.path_clearance_m, tree
    )
    r = rng.uniform(*spec.bush_radius_m, len(xy))
    ground = terrain.height(xy[:, 0], xy[:, 1])
    bushes = meshes.instances(
        meshes.sphere(1),
        np.c_[r, r * rng.uniform(0.6, 1.0, len(r)), 0.7 * r],
        rng.uniform(0, np.pi, len(r)),
        np.c_[xy, ground + 0.2 * r],
    )

    # sparse low plants: thin cones
    xy, _ = _scatter(rng, terrain, spec.sparse_per_ha, uniform((0.05, 0.15)), 0.3, tree)
    h = rng.uniform(*spec.sparse_height_m, len(xy))
    ground = terrain.height(xy[:, 0], xy[:, 1])
    sparse = meshes.instances(
        meshes.cone(5),
        np.c_[0.3 * h, 0.3 * h, h + 0.1],
        rng.uniform(0, np.pi, len(h)),
        np.c_[xy, ground - 0.1],
    )

    # rocks: icospheres with radial jitter, flattened and half buried
    xy, _ = _scatter(
        rng, terrain, spec.rocks_per_ha, uniform(spec.rock_radius_m), spec.path_clearance_m, tree
    )
    r = rng.uniform(*spec.rock_radius_m, len(xy))
    ground = terrain.height(xy[:, 0], xy[:, 1])
    template = meshes.sphere(1)
    jitter = rng.uniform(0.75, 1.2, (len(r), len(template[0])))
    rocks = meshes.instances(
        template, np.c_[r, r, 0.6 * r], rng.uniform(0, np.pi, len(r)), np.c_[xy, ground], jitter
    )

    layers = [
        _Layer(SemanticClass.TRUNK, *trunks),
        _Layer(SemanticClass.VEGETATION, *canopies),
        _Layer(SemanticClass.VEGETATION, *bushes),
        _Layer(SemanticClass.VEGETATION, *sparse),
        _Layer(SemanticClass.OTHER_OBJECT, *rocks),
    ]
    return layers


def _merge(
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], owner: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One mesh from several (vertices, triangles, ...) with ``owner`` per triangle."""
    vertices, triangles, offset = [], [], 0
    for v, f, _ in parts:
        vertices.append(v)
        triangles.append(f + offset)
        offset += len(v)
    return np.concatenate(vertices), np.concatenate(triangles), owner
