"""A global-shutter pinhole camera rendered by ray casting: one ray per pixel, simple shading.

Pixel (u, v) looks along K^-1 [u, v, 1] in the optical frame (z forward, x right, y down;
pixel centres at integer coordinates, as OpenCV and CameraInfo mean it). Surfaces get a
per-class colour with per-face texture (actors: a colour per part and actor, from
:mod:`rugslam.sim.appearance`), Lambertian sun light plus ambient, and haze towards
a sky gradient with distance. The render also tells which actor each pixel shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.sim.actors import Actors
from rugslam.sim.groundtruth import box_corners
from rugslam.sim.robot import RobotTrajectory
from rugslam.sim.scenario import CameraSpec
from rugslam.sim.world import World
from rugslam.types import CameraInfo, Image, SemanticClass

#: Albedo (RGB, 0..1) per class (actors without their own colours take their class's).
ALBEDO = {
    SemanticClass.TERRAIN: (0.46, 0.38, 0.25),
    SemanticClass.TRUNK: (0.33, 0.22, 0.13),
    SemanticClass.VEGETATION: (0.18, 0.42, 0.14),
    SemanticClass.OTHER_OBJECT: (0.52, 0.51, 0.48),
    SemanticClass.PERSON: (0.80, 0.18, 0.12),
    SemanticClass.TROLLEY: (0.95, 0.72, 0.08),
}
_ALBEDO_LUT = np.zeros((256, 3), np.float32)
for _cls, _rgb in ALBEDO.items():
    _ALBEDO_LUT[int(_cls)] = _rgb
_ALBEDO_LUT_T = np.ascontiguousarray(_ALBEDO_LUT.T)  # (3, 256), channel-major
_SKY_HORIZON = np.array([0.78, 0.84, 0.90], np.float32)
_SKY_ZENITH = np.array([0.33, 0.52, 0.85], np.float32)
_AMBIENT = 0.35
#: Points nearer than this (m) to the image plane are not projected.
NEAR_M = 0.05
#: Rows per matrix product: small enough (rows * 9 multiply-adds) that OpenBLAS keeps it on one
#: thread, as waking a second one costs far more than the product on a busy machine. Each row
#: is computed the same way in a block as in the whole, so the values are unchanged.
_ROWS_PER_PRODUCT = 16384


@dataclass
class Rendering:
    """One rendered image and which actor each pixel shows."""

    image: Image  # rgb8
    actor: np.ndarray  # (H, W) index of the actor seen, -1 for none
    T_map_camera: np.ndarray  # (4, 4) pose of the optical frame when the image was taken


class Camera:
    """Intrinsics, pixel rays and rendering."""

    def __init__(self, spec: CameraSpec, T_base_camera: np.ndarray, actor_colours: np.ndarray | None = None):
        """``actor_colours`` (M, P, 3) albedo per actor and part (None: the class colour)."""
        self.spec = spec
        self.actor_colours = actor_colours
        self.T_base_camera = T_base_camera
        K = np.array([[spec.fx, 0.0, spec.cx], [0.0, spec.fy, spec.cy], [0.0, 0.0, 1.0]])
        self.info = CameraInfo(width=spec.width, height=spec.height, K=K, D=np.zeros(5), frame_id="camera")
        u, v = np.meshgrid(np.arange(spec.width, dtype=np.float64), np.arange(spec.height, dtype=np.float64))
        rays = np.stack([(u - spec.cx) / spec.fx, (v - spec.cy) / spec.fy, np.ones_like(u)], axis=-1)
        self._rays = (rays / np.linalg.norm(rays, axis=-1, keepdims=True)).reshape(-1, 3).astype(np.float32)
        az, el = np.radians(spec.sun_azimuth_deg), np.radians(spec.sun_elevation_deg)
        self._sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], np.float32)

    def render(
        self, world: World, actors: Actors, robot: RobotTrajectory, t_s: float, stamp_ns: int
    ) -> Rendering:
        """The image taken at simulated time ``t_s``, stamped ``stamp_ns``."""
        T = robot.poses(t_s)[0] @ self.T_base_camera
        dirs = _rotate_rows(self._rays, np.ascontiguousarray(T[:3, :3].T, dtype=np.float32))
        static = world.cast(np.broadcast_to(T[:3, 3], dirs.shape), dirs)
        distance = static.distance
        semantic = static.semantic  # a fresh array: safe to overwrite
        normal = static.normal.copy()
        texture = (0.8 + 0.4 * static.texture).astype(np.float32)
        seen = np.full(len(dirs), -1, np.int64)

        centres, yaws = actors.boxes(np.array([t_s]))
        near = self._actor_pixels(centres[0], actors, T)
        moving = actors.intersect(T[None, :3, 3], dirs[near][None].astype(np.float64), centres, yaws)
        front = moving.distance < distance[near]
        pix = near[front]
        distance[pix] = moving.distance[front]
        seen[pix] = moving.index[front]
        semantic[pix] = actors.semantic[moving.index[front]]
        normal[pix] = moving.normal[front]
        texture[pix] = 1.0
        part = moving.part[front]

        # Lambert with the face turned towards the camera, ambient, haze towards the sky. Colours
        # are channel-major (3, N): the same arithmetic as (N, 3), in long contiguous loops.
        towards_sun = normal @ self._sun
        lit = np.where(np.einsum("ij,ij->i", normal, dirs) > 0, -towards_sun, towards_sun)
        light = _AMBIENT + (1 - _AMBIENT) * np.clip(lit, 0.0, None)
        surface = np.take(_ALBEDO_LUT_T, semantic, axis=1)
        if self.actor_colours is not None and len(pix):
            surface[:, pix] = self.actor_colours[seen[pix], part].T
        surface *= texture * light
        up = np.clip(dirs[:, 2], 0.0, 1.0)
        sky = _SKY_HORIZON[:, None] + up * (_SKY_ZENITH - _SKY_HORIZON)[:, None]
        hit = np.isfinite(distance)
        haze = np.zeros(len(dirs), np.float32)
        haze[hit] = np.exp(-distance[hit] / self.spec.fog_distance_m)
        surface -= sky
        surface *= haze
        rgb = np.add(sky, surface, out=sky)
        shape = (self.spec.height, self.spec.width)
        np.clip(rgb, 0, 1, out=rgb)
        rgb *= 255
        rgb += 0.5
        pixels = np.ascontiguousarray(rgb.astype(np.uint8).T).reshape(*shape, 3)
        return Rendering(Image(stamp_ns, pixels, "rgb8", "camera"), seen.reshape(shape), T)

    def _actor_pixels(self, centres: np.ndarray, actors: Actors, T_map_camera: np.ndarray) -> np.ndarray:
        """Flat indices of the pixels whose rays may meet an actor (its bounding sphere's image)."""
        spec = self.spec
        mask = np.zeros((spec.height, spec.width), bool)
        local = (centres - T_map_camera[:3, 3]) @ T_map_camera[:3, :3]
        for (x, y, z), actor in zip(local, actors.actors, strict=True):
            r = np.linalg.norm(actor.size) / 2
            if z + r <= NEAR_M:
                continue  # wholly behind the image plane
            # image of the part of the sphere's bounding cube in front of the image plane
            near_z, far_z = max(z - r, NEAR_M), z + r
            u = spec.cx + spec.fx * np.array([x - r, x + r])[:, None] / np.array([near_z, far_z])[None, :]
            v = spec.cy + spec.fy * np.array([y - r, y + r])[:, None] / np.array([near_z, far_z])[None, :]
            u0, u1 = (
                int(np.clip(np.floor(u.min()), 0, spec.width)),
                int(np.clip(np.ceil(u.max()) + 1, 0, spec.width)),
            )
            v0, v1 = (
                int(np.clip(np.floor(v.min()), 0, spec.height)),
                int(np.clip(np.ceil(v.max()) + 1, 0, spec.height)),
            )
            mask[v0:v1, u0:u1] = True
        return np.flatnonzero(mask)

    def visible_boxes(
        self, rendering: Rendering, actors: Actors, centres: np.ndarray, yaws: np.ndarray
    ) -> list[np.ndarray | None]:
        """Each actor's image box (:meth:`box2d`) in ``rendering``, None where it shows fewer than
        ``min_visible_pixels`` pixels; ``centres`` (M, 3) and ``yaws`` (M,) at the image's time."""
        pixels = np.bincount(rendering.actor.ravel() + 1, minlength=len(actors) + 1)[1:]
        out: list[np.ndarray | None] = []
        for m, actor in enumerate(actors.actors):
            box = None
            if int(pixels[m]) >= self.spec.min_visible_pixels:
                corners = box_corners(centres[m], actor.size, yaws[m])
                box = self.box2d(corners, rendering.T_map_camera, rendering.actor == m)
            out.append(box)
        return out

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of points (N, 3) in the optical frame (z > 0)."""
        p = points_camera @ self.info.K.T
        return p[:, :2] / p[:, 2:3]

    def box2d(self, corners_map: np.ndarray, T_map_camera: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        """Image box (u_min, v_min, u_max, v_max) of a 3D box's 8 corners (8, 3), clipped to the image.

        When every corner is in front of the camera this is the box of their projections (the
        whole object, occluded parts included, cut at the image border); when the object
        reaches behind the camera, the projections are unbounded, so the box of the pixels
        that show it (``mask``, (H, W) bool) stands in. None when it does not reach the image.
        """
        corners = (corners_map - T_map_camera[:3, 3]) @ T_map_camera[:3, :3]
        w, h = self.spec.width - 1, self.spec.height - 1
        if np.all(corners[:, 2] > NEAR_M):
            uv = self.project(corners)
            lo = np.maximum(uv.min(axis=0), 0.0)
            hi = np.minimum(uv.max(axis=0), [w, h])
            return np.r_[lo, hi] if np.all(hi >= lo) else None
        v, u = np.nonzero(mask)
        return np.array([u.min(), v.min(), u.max(), v.max()], dtype=np.float64) if len(u) else None


def _rotate_rows(vectors: np.ndarray, R_T: np.ndarray) -> np.ndarray:
    """``vectors @ R_T`` for row vectors (N, 3) float32, in blocks of :data:`_ROWS_PER_PRODUCT` rows."""
    out = np.empty(vectors.shape, vectors.dtype)
    for start in range(0, len(vectors), _ROWS_PER_PRODUCT):
        stop = start + _ROWS_PER_PRODUCT
        np.matmul(vectors[start:stop], R_T, out=out[start:stop])
    return out
