"""Moving actors: pedestrians and trolleys walking routes over the terrain.

An actor is an upright union of boxes (legs, torso, head; or wheels, basket, handle) whose
bounding box is exactly the actor's ground-truth box. It moves along a :class:`Route` with a
:class:`SpeedProfile`; its feet stand on the terrain mesh, its heading is the route's tangent.
Rays are intersected with actors analytically (slab test per box) at each ray's own time, so
the ground truth has no time granularity at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.sim.paths import Route, SpeedProfile
from rugslam.sim.terrain import Terrain
from rugslam.types import SemanticClass

#: Parts as boxes (min corner, max corner) in units of the actor's size: x in [-0.5, 0.5]
#: along the heading, y in [-0.5, 0.5] to the left, z in [0, 1] up from the feet. Their union
#: spans the whole unit box, so the parts' bounding box is the actor's size.
PARTS: dict[SemanticClass, np.ndarray] = {
    SemanticClass.PERSON: np.array(
        [
            [[-0.3, -0.35, 0.0], [0.3, 0.35, 0.5]],  # legs
            [[-0.5, -0.5, 0.5], [0.5, 0.5, 0.84]],  # torso and arms
            [[-0.3, -0.2, 0.84], [0.3, 0.2, 1.0]],  # head
        ]
    ),
    SemanticClass.TROLLEY: np.array(
        [
            [[-0.4, -0.45, 0.0], [0.4, 0.45, 0.22]],  # wheels and frame
            [[-0.3, -0.5, 0.22], [0.5, 0.5, 0.75]],  # basket
            [[-0.5, -0.4, 0.45], [-0.4, 0.4, 1.0]],  # handle at the back
        ]
    ),
}


@dataclass
class Actor:
    """One moving object; ``instance`` is its id in labels and ground truth (1, 2, ...)."""

    instance: int
    semantic: SemanticClass
    size: np.ndarray  # (3,) length, width, height, metres
    route: Route
    profile: SpeedProfile
    start_distance_m: float  # arc length along the route at t = 0

    def distance(self, t: np.ndarray) -> np.ndarray:
        """Arc length (m) along the route at times t (s)."""
        return np.minimum(self.start_distance_m + self.profile.distance(t), self.route.length_m)

    def boxes(self, t: np.ndarray, terrain: Terrain) -> tuple[np.ndarray, np.ndarray]:
        """Box centres (N, 3) in map and yaws (N,) rad at times t (N,) s."""
        s = self.distance(np.atleast_1d(t))
        xy = self.route.point(s)
        ground = terrain.surface_height(xy[:, 0], xy[:, 1])  # feet on the surface the sensors see
        return np.c_[xy, ground + self.size[2] / 2], self.route.heading(s)

    def part_boxes(self) -> np.ndarray:
        """Parts (P, 2, 3) in the box frame (origin at the box centre), metres."""
        parts = PARTS[self.semantic] * self.size
        parts[:, :, 2] -= self.size[2] / 2
        return parts


@dataclass
class ActorHits:
    """First hits of N rays with the actors."""

    distance: np.ndarray  # (N,) m, inf where no actor was hit
    index: np.ndarray  # (N,) index into the actor list, -1 where none
    normal: np.ndarray  # (N, 3) unit face normal in map
    part: np.ndarray  # (N,) index of the part hit (into PARTS[class]), -1 where none


class Actors:
    """All actors of a scenario, with their poses at any time and ray intersection."""

    def __init__(self, actors: list[Actor], terrain: Terrain):
        self.actors = actors
        self.terrain = terrain
        self.semantic = np.array([int(a.semantic) for a in actors], np.int64)  # class id per actor index

    def __len__(self) -> int:
        return len(self.actors)

    def boxes(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres (T, M, 3) and yaws (T, M) of all M actors at times t (T,)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        centres = np.zeros((len(t), len(self.actors), 3))
        yaws = np.zeros((len(t), len(self.actors)))
        for m, actor in enumerate(self.actors):
            centres[:, m], yaws[:, m] = actor.boxes(t, self.terrain)
        return centres, yaws

    def intersect(
        self, origins: np.ndarray, directions: np.ndarray, centres: np.ndarray, yaws: np.ndarray
    ) -> ActorHits:
        """Intersect G groups of R rays with the actors; results are flat, (G * R,), group-major.

        Group g's rays start at ``origins[g]`` (G, 3) along unit ``directions[g]`` (G, R, 3),
        all in map, and see the actors as they are at that group's time: ``centres[g]``
        (G, M, 3), ``yaws[g]`` (G, M), from :meth:`boxes`. A lidar column or a camera image is
        a group. Only rays inside the cone each actor's bounding sphere subtends from the
        group's origin get the exact test.
        """
        n_group, n_ray = directions.shape[:2]
        best = np.full(n_group * n_ray, np.inf)
        index = np.full(n_group * n_ray, -1, np.int64)
        normal = np.zeros((n_group * n_ray, 3))
        part = np.full(n_group * n_ray, -1, np.int64)
        for m, actor in enumerate(self.actors):
            to_centre = centres[:, m] - origins  # (G, 3)
            dist = np.linalg.norm(to_centre, axis=1)
            radius = np.linalg.norm(actor.size) / 2
            inside = dist <= radius
            # rays within the sphere's angular radius of its centre (all rays if inside it)
            cos_cone = np.where(
                inside, -1.0, np.sqrt(np.maximum(1 - (radius / np.maximum(dist, radius)) ** 2, 0))
            )
            unit = to_centre / np.maximum(dist, 1e-12)[:, None]
            cos_angle = np.matmul(directions, unit[:, :, None])[:, :, 0]  # (G, R)
            g, r = np.nonzero(cos_angle >= cos_cone[:, None])
            if len(g) == 0:
                continue
            c, s = np.cos(yaws[g, m]), np.sin(yaws[g, m])
            o = _unrotate(-to_centre[g], c, s)
            d = _unrotate(directions[g, r], c, s)
            hit_dist, local_normal, hit_part = _first_box_hit(o, d, actor.part_boxes())
            flat = g * n_ray + r
            closer = hit_dist < best[flat]
            best[flat[closer]] = hit_dist[closer]
            index[flat[closer]] = m
            normal[flat[closer]] = _rotate(local_normal[closer], c[closer], s[closer])
            part[flat[closer]] = hit_part[closer]
        return ActorHits(best, index, normal, part)


def _unrotate(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotate vectors (N, 3) by -yaw about z (map -> box frame)."""
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def _rotate(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotate vectors (N, 3) by +yaw about z (box -> map frame)."""
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def _first_box_hit(
    o: np.ndarray, d: np.ndarray, parts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slab test of rays (origins o, directions d, (N, 3)) against axis-aligned boxes (P, 2, 3).

    Returns the distance to the nearest entry (inf: miss; rays starting inside a box miss it),
    the outward normal (N, 3) of the face entered and the index (N,) of the box entered (-1: miss).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        best = np.full(len(o), np.inf)
        axis = np.zeros(len(o), np.int64)
        part = np.full(len(o), -1, np.int64)
        for p, (lo, hi) in enumerate(parts):
            t1, t2 = (lo - o) * inv, (hi - o) * inv
            near, far = np.fmin(t1, t2), np.fmax(t1, t2)
            # max / min over the 3 axes, column by column: a short-axis reduction is far slower
            t_in = np.maximum(np.maximum(near[:, 0], near[:, 1]), near[:, 2])
            t_out = np.minimum(np.minimum(far[:, 0], far[:, 1]), far[:, 2])
            hit = (t_in <= t_out) & (t_in > 0) & (t_in < best)
            best[hit] = t_in[hit]
            axis[hit] = near[hit].argmax(axis=1)
            part[hit] = p
    normal = np.zeros((len(o), 3))
    rows = np.arange(len(o))
    normal[rows, axis] = -np.sign(d[rows, axis])
    return best, normal, part
