"""Rugged terrain: an analytic height function and the triangle mesh sampled from it.

The height is a multi-octave sum of random plane waves (each octave halves the wavelength
and scales the amplitude by the persistence), plus Gaussian bumps and ditches. Being
analytic, it can be evaluated anywhere (actor feet, robot wheels) and is smooth; the mesh
samples it on a regular grid, fine enough that the two agree to a couple of centimetres.
"""

from __future__ import annotations

import functools

import numpy as np

from rugslam.sim.scenario import TerrainSpec

HECTARE_M2 = 10_000.0
#: Points per block when summing bumps (bounds the (points x bumps) temporary).
_CHUNK = 8192


class Terrain:
    """The height field z = h(x, y) over the square [-size/2, size/2]^2 of ``map``."""

    def __init__(self, spec: TerrainSpec, rng: np.random.Generator):
        self.spec = spec
        self.half_size_m = spec.size_m / 2
        n_waves = spec.octaves * spec.waves_per_octave
        octave = np.repeat(np.arange(spec.octaves), spec.waves_per_octave)
        angle = rng.uniform(0, 2 * np.pi, n_waves)
        wavenumber = 2 * np.pi * 2.0**octave / spec.base_wavelength_m
        self._k = wavenumber[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)  # (W, 2) rad/m
        self._phase = rng.uniform(0, 2 * np.pi, n_waves)
        # sqrt(2 / M) makes each octave's height std equal to its amplitude
        self._amp = spec.amplitude_m * spec.persistence**octave * np.sqrt(2.0 / spec.waves_per_octave)

        area_ha = spec.size_m**2 / HECTARE_M2
        n_bumps = rng.poisson(spec.bumps_per_ha * area_ha)
        self._bump_xy = rng.uniform(-self.half_size_m, self.half_size_m, (n_bumps, 2))
        self._bump_h = rng.uniform(*spec.bump_height_m, n_bumps)
        self._bump_r = rng.uniform(*spec.bump_radius_m, n_bumps)

        start = rng.uniform(-self.half_size_m, self.half_size_m, (spec.ditches, 2))
        heading = rng.uniform(0, 2 * np.pi, spec.ditches)
        length = rng.uniform(*spec.ditch_length_m, spec.ditches)
        self._ditch_a = start
        self._ditch_b = start + length[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        self._ditch_depth = rng.uniform(*spec.ditch_depth_m, spec.ditches)
        self._ditch_width = rng.uniform(*spec.ditch_width_m, spec.ditches)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Terrain height (m) at map coordinates x, y (m); any matching shapes."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        xy = np.stack([x.ravel(), y.ravel()], axis=1)
        z = np.cos(xy @ self._k.T + self._phase) @ self._amp
        for chunk in range(0, len(xy), _CHUNK):
            part = xy[chunk : chunk + _CHUNK]
            d2 = ((part[:, None, :] - self._bump_xy[None]) ** 2).sum(axis=2)
            z[chunk : chunk + _CHUNK] += np.exp(-d2 / (2 * self._bump_r**2)) @ self._bump_h
        z -= self._ditches(xy)
        return z.reshape(x.shape)

    def _ditches(self, xy: np.ndarray) -> np.ndarray:
        """Depth (m) the ditches cut at points (N, 2): Gaussian across a segment."""
        cut = np.zeros(len(xy))
        ditches = zip(self._ditch_a, self._ditch_b, self._ditch_depth, self._ditch_width, strict=True)
        for a, b, depth, w in ditches:
            ab = b - a
            u = np.clip(((xy - a) @ ab) / (ab @ ab), 0.0, 1.0)
            d2 = ((xy - a - u[:, None] * ab) ** 2).sum(axis=1)
            cut += depth * np.exp(-d2 / (2 * w**2))
        return cut

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """The mesh grid: 1D coordinates (n,) and heights (n, n) indexed [iy, ix].

        The same function as :meth:`height`, evaluated the fast way a grid allows: each wave
        cos(kx x + ky y + phase) factors into exp(i kx x) exp(i ky y), so the sum over waves is
        one complex matrix product; bumps are added only in the window where they matter.
        """
        n = int(round(self.spec.size_m / self.spec.mesh_resolution_m)) + 1
        c = np.linspace(-self.half_size_m, self.half_size_m, n)
        along_y = (self._amp * np.exp(1j * self._phase)) * np.exp(1j * np.outer(c, self._k[:, 1]))
        along_x = np.exp(1j * np.outer(c, self._k[:, 0]))
        Z = (along_y @ along_x.T).real
        for centre, h, r in zip(self._bump_xy, self._bump_h, self._bump_r, strict=True):
            # beyond 6 sigma a bump adds < 2e-8 of its height: below float32 mesh precision
            lo = np.searchsorted(c, centre - 6 * r)
            hi = np.searchsorted(c, centre + 6 * r)
            wx, wy = c[lo[0] : hi[0]], c[lo[1] : hi[1]]
            d2 = (wy[:, None] - centre[1]) ** 2 + (wx[None, :] - centre[0]) ** 2
            Z[lo[1] : hi[1], lo[0] : hi[0]] += h * np.exp(-d2 / (2 * r**2))
        X, Y = np.meshgrid(c, c)
        Z -= self._ditches(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(Z.shape)
        return c, Z

    def surface_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height (m) of the terrain mesh itself at x, y (m): what the sensors see.

        Each grid cell is split along its (i, j) -> (i+1, j+1) diagonal into the two
        triangles of :meth:`mesh`, so this is that piecewise-linear surface exactly; it is
        also far cheaper than :meth:`height`, which matters for per-column actor poses.
        """
        c, Z = self.grid_heights
        step = c[1] - c[0]
        fx = np.clip((np.asarray(x, dtype=np.float64) - c[0]) / step, 0, len(c) - 1 - 1e-9)
        fy = np.clip((np.asarray(y, dtype=np.float64) - c[0]) / step, 0, len(c) - 1 - 1e-9)
        i, j = fx.astype(np.int64), fy.astype(np.int64)
        u, v = fx - i, fy - j
        za, zb, zc, zd = Z[j, i], Z[j, i + 1], Z[j + 1, i], Z[j + 1, i + 1]
        # triangle (a, b, d) where u >= v, triangle (a, d, c) where u < v
        return np.where(u >= v, za + u * (zb - za) + v * (zd - zb), za + v * (zc - za) + u * (zd - zc))

    @functools.cached_property
    def grid_heights(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`grid`, computed once."""
        return self.grid()

    @functools.cached_property
    def _mesh(self) -> tuple[np.ndarray, np.ndarray]:
        return self._build_mesh()

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangle mesh of the grid (computed once): vertices (n*n, 3), triangles (2(n-1)^2, 3)."""
        return self._mesh

    def _build_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangle mesh of the grid: vertices (n*n, 3) float64, triangles (2(n-1)^2, 3) int64."""
        c, Z = self.grid_heights
        n = c.size
        X, Y = np.meshgrid(c, c)
        vertices = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
        a = (j * n + i).ravel()
        b, c, d = a + 1, a + n, a + n + 1
        # counter-clockwise seen from above, so face normals point up
        triangles = np.concatenate([np.stack([a, b, d], axis=1), np.stack([a, d, c], axis=1)])
        return vertices, triangles

    @functools.cached_property
    def max_slope_deg(self) -> float:
        """Steepest face of the terrain mesh, degrees from horizontal."""
        vertices, triangles = self.mesh()
        return float(np.degrees(np.max(face_slopes(vertices, triangles))))


def face_slopes(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Angle (rad) between each face's normal and +z."""
    p = vertices[triangles]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return np.arccos(np.abs(normal[:, 2]) / np.linalg.norm(normal, axis=1))
