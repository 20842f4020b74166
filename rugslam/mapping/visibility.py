"""Free-space evidence from range images: was a place seen empty by another sweep's rays?

As Removert and DUFOMap reason: if a ray of sweep j passed through the place of point q and
ended beyond it, nothing was at q at time j. A point that other sweeps saw through is
dynamic; a point no other ray reached (a tree first coming into view, a wall behind an
occluder) has no such evidence and stays static, so new static structure is never removed.

Each sweep keeps one spherical range image about its sensor origin (azimuth x elevation
bins of about ``resolution_deg``), holding the nearest range per pixel. The image is
min-filtered over the 3x3 pixels around (those with returns), so a place counts as seen free
only when the rays around it all went further: at grazing incidence the ground between two
beams must not look free, nor a thin trunk that one sweep's beams happened to miss. Where no
ray around returned (sky, beyond range) nothing is known, and nothing is free.

Speed (the mapper projects some 5k candidates into 15 images per sweep): the images are
aligned with the ``map`` axes at the sensor's origin, not with the sensor's own axes, so a
projection is a subtraction (no rotation); azimuth and elevation come from a polynomial
arctangent in float32 (:func:`_atan_unit`, within 0.09 deg of the true one, continuous and
monotonic, so pixels are about ``resolution_deg`` wide and every place has one pixel) instead
of ``np.arctan2``, which costs numpy some 10x more; and :class:`FreeSpace` keeps the recent
sweeps' images in one ring buffer, so a candidate set is tested against all of them in one
batch of array operations.
"""

from __future__ import annotations

import numpy as np

_F = np.float32
_HALF_PI = _F(np.pi / 2)


def _atan_unit(a: np.ndarray) -> np.ndarray:
    """arctan(a) for a in [0, 1] (float32): a*pi/4 + a*(1 - a)*(0.2447 + 0.0663*a), error < 0.0015 rad.

    Exact at 0 and 1, so the octants below join continuously."""
    return a * _F(np.pi / 4) + a * (_F(1) - a) * (_F(0.2447) + _F(0.0663) * a)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """min/max of two non-negative arrays, 0 where both are 0."""
    hi = np.maximum(num, den)
    return np.minimum(num, den) / np.maximum(hi, _F(1e-30))


def spherical(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Azimuth in [-pi, pi], elevation in [-pi/2, pi/2] (rad) and range (m) of offsets (float32
    arrays of any one shape) from a sensor origin, in ``map`` axes."""
    ax, ay, az = np.abs(dx), np.abs(dy), np.abs(dz)
    t = _atan_unit(_ratio(ay, ax))
    t = np.where(ay > ax, _HALF_PI - t, t)
    t = np.where(dx < 0, _F(np.pi) - t, t)
    azimuth = np.where(dy < 0, -t, t)
    rho2 = dx * dx + dy * dy
    rho = np.sqrt(rho2)
    e = _atan_unit(_ratio(az, rho))
    e = np.where(az > rho, _HALF_PI - e, e)
    elevation = np.where(dz < 0, -e, e)
    return azimuth, elevation, np.sqrt(rho2 + dz * dz)


class _Grid:
    """The pixel grid of a resolution: ``rows`` elevation bins by ``cols`` azimuth bins."""

    def __init__(self, resolution_deg: float) -> None:
        if not resolution_deg > 0:
            raise ValueError(f"range image resolution must be positive, got {resolution_deg} deg")
        self.res = float(np.deg2rad(resolution_deg))
        self.cols = int(np.ceil(2 * np.pi / self.res))
        self.rows = int(np.ceil(np.pi / self.res)) + 1

    @property
    def pixels(self) -> int:
        return self.rows * self.cols

    def project(self, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat pixel (int64) and range (m, float32) of offsets (float32) from the origin."""
        azimuth, elevation, rng = spherical(dx, dy, dz)
        # pixel centres on multiples of the resolution (where a regular sensor's beams and
        # columns fire: their rays then fall inside pixels, not on the borders between them)
        inv = _F(1 / self.res)
        col = ((azimuth + _F(np.pi)) * inv + _F(0.5)).astype(np.int64)
        # col is in [0, cols] (azimuth in [-pi, pi]): the wrap of ``% cols`` is the one column
        # past the end, and an integer remainder costs numpy 4x the whole projection's arithmetic
        col[col >= self.cols] -= self.cols
        row = np.clip(((elevation + _HALF_PI) * inv + _F(0.5)).astype(np.int64), 0, self.rows - 1)
        return row * self.cols + col, rng

    def nearest(self, offsets: np.ndarray) -> np.ndarray:
        """(rows, cols) float32 nearest range per pixel of offsets (N, 3) m from the origin
        (inf = no return)."""
        d = np.asarray(offsets, _F)
        pix, rng = self.project(d[:, 0], d[:, 1], d[:, 2])
        flat = np.full(self.pixels, np.inf, _F)
        np.minimum.at(flat, pix, rng)
        return flat.reshape(self.rows, self.cols)

    def image(self, offsets: np.ndarray, dilate: bool) -> np.ndarray:
        """(rows, cols) float32 nearest range per pixel of offsets (N, 3) m from the origin
        (0 = unknown); ``dilate``: the 3x3 minimum over pixels with returns (wrapping in azimuth)."""
        image = self.nearest(offsets)
        if dilate:
            image = min_3x3(image)
        image[np.isinf(image)] = 0.0
        return image


def min_3x3(image: np.ndarray) -> np.ndarray:
    """The minimum over each pixel's 3x3 neighbourhood of a (rows, cols) image: rows (elevation)
    clamped at the edges, columns (azimuth) wrapping around.

    What ``scipy.ndimage.minimum_filter(image, 3, mode=("nearest", "wrap"))`` gives (a minimum
    is exact, so the very same values), as six in-place minima of shifted slices: some 4x
    cheaper on a range image than the general filter."""
    across = image.copy()  # along azimuth first: left and right neighbours, wrapping
    np.minimum(across[:, 1:], image[:, :-1], out=across[:, 1:])
    np.minimum(across[:, :1], image[:, -1:], out=across[:, :1])
    np.minimum(across[:, :-1], image[:, 1:], out=across[:, :-1])
    np.minimum(across[:, -1:], image[:, :1], out=across[:, -1:])
    out = across.copy()  # then along elevation: the rows above and below (none past the edges)
    np.minimum(out[1:], across[:-1], out=out[1:])
    np.minimum(out[:-1], across[1:], out=out[:-1])
    return out


def _columns(q: np.ndarray) -> np.ndarray:
    """(3, M) float64 rows of points (M, 3), contiguous."""
    return np.ascontiguousarray(np.asarray(q, np.float64).reshape(-1, 3).T)


class RangeImage:
    """The nearest return per (elevation, azimuth) pixel of one sweep, about its sensor origin."""

    def __init__(
        self,
        points_map: np.ndarray,
        T_map_lidar: np.ndarray,
        resolution_deg: float = 1.0,
        dilate: bool = True,
    ) -> None:
        """``points_map`` (N, 3) m: the sweep's points (e.g. voxel centroids) in ``map``;
        ``T_map_lidar`` (4, 4): the sensor pose whose origin the rays leave from (the image's
        axes are ``map``'s); ``dilate``: the 3x3 minimum (off: each pixel's own nearest
        return, as Removert compares)."""
        self.grid = _Grid(resolution_deg)
        self.origin = np.asarray(T_map_lidar, float)[:3, 3].copy()
        self.image = self.grid.image(np.asarray(points_map, float).reshape(-1, 3) - self.origin, dilate)

    def _project(self, q_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = _columns(q_map) - self.origin[:, None]
        return self.grid.project(c[0].astype(_F), c[1].astype(_F), c[2].astype(_F))

    def ranges(self, q_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For points (M, 3): this sweep's range at their pixel (0 = unknown) and their own range, m."""
        pix, rng = self._project(q_map)
        return self.image.ravel()[pix], rng

    def seen_free(self, q_map: np.ndarray, margin_m: float, margin_per_m: float = 0.0) -> np.ndarray:
        """Whether this sweep's rays went beyond each point (M, 3) by more than
        ``margin_m + margin_per_m * range`` (m): the place was empty at this sweep's time."""
        if len(q_map) == 0:
            return np.zeros(0, bool)
        scan, rng = self.ranges(q_map)
        return scan > rng + margin_m + margin_per_m * rng


class FreeSpace:
    """The dilated range images of the most recent sweeps (a ring of ``capacity``), tested in one batch."""

    def __init__(self, resolution_deg: float, capacity: int) -> None:
        self.grid = _Grid(resolution_deg)
        self.capacity = max(int(capacity), 1)
        self._images = np.zeros((self.capacity, self.grid.pixels), _F)
        self._raw = np.zeros((self.capacity, self.grid.pixels), _F)  # undilated: each pixel's own return
        self._origins = np.zeros((self.capacity, 3))
        self._sweeps = np.full(self.capacity, -1, np.int64)  # -1: empty
        self._stamps = np.zeros(self.capacity, np.int64)  # ns, each image's sweep time
        self._next = 0

    def __len__(self) -> int:
        return int(np.count_nonzero(self._sweeps >= 0))

    @property
    def sweeps(self) -> np.ndarray:
        """Sweep indices held (in ring order)."""
        return self._sweeps[self._sweeps >= 0]

    def add(self, sweep: int, points_map: np.ndarray, origin: np.ndarray, stamp_ns: int = 0) -> None:
        """Hold sweep ``sweep``'s image of points (N, 3) m seen from ``origin`` (3,) m at time
        ``stamp_ns``; the oldest image goes when the ring is full."""
        origin = np.asarray(origin, float).reshape(3)
        slot = self._next
        nearest = self.grid.nearest(np.asarray(points_map, float) - origin)  # inf: no return
        # a return at range 0 counts as none, as the stored image (0 = unknown) says
        nearest[nearest == 0] = np.inf
        dilated = min_3x3(nearest)  # the 3x3 minimum over pixels with returns only
        raw = self._raw[slot].reshape(nearest.shape)
        np.copyto(raw, nearest)
        raw[np.isinf(nearest)] = 0.0
        dilated[np.isinf(dilated)] = 0.0
        self._images[slot] = dilated.ravel()
        self._origins[slot] = origin
        self._sweeps[slot] = sweep
        self._stamps[slot] = stamp_ns
        self._next = (slot + 1) % self.capacity

    def drop_before(self, sweep: int) -> None:
        """Forget the images of sweeps before ``sweep``."""
        self._sweeps[(self._sweeps >= 0) & (self._sweeps < sweep)] = -1

    def free_counts(
        self, q_map: np.ndarray, exclude: int, margin_m: float, margin_per_m: float = 0.0
    ) -> np.ndarray:
        """Per point (M, 3) m: how many held sweeps other than ``exclude`` saw through it, i.e.
        their rays went beyond it by more than ``margin_m + margin_per_m * range``."""
        return self.votes(q_map, exclude, margin_m, margin_per_m)[0]

    def votes(
        self,
        q_map: np.ndarray,
        exclude: int,
        margin_m: float,
        margin_per_m: float = 0.0,
        veto_s: float = 0.0,
        newest: int | None = None,
        veto_min_free: int = 0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per point (M, 3) m, over the held sweeps other than ``exclude``: how many saw through
        it (their rays went beyond it by more than ``margin = margin_m + margin_per_m * range``),
        and whether a sweep at least ``veto_s`` away in time from ``exclude`` saw a return in
        the point's own pixel (undilated) within ``margin`` of its range (off when 0).

        Why the second: a moving object occupies its place only while it passes, so only sweeps
        near in time see it there; a place that a sweep long before or after also saw occupied
        is static structure that the other sweeps' rays happened to miss (a thin beam, a rail,
        an edge between a scan pattern's rays), not something that moved through.

        ``newest``: only the held sweeps up to this index vote (None: all held).
        ``veto_min_free``: the veto is computed only for the points that at least this many
        sweeps saw through (False for the others): a caller that removes a point only when
        enough sweeps saw through it and none vetoes needs no veto elsewhere, and on the test
        scenarios some 1.5 % of the residual test's candidates are seen free by two sweeps."""
        held = (self._sweeps >= 0) & (self._sweeps != exclude)
        if newest is not None:
            held &= self._sweeps <= newest
        use = np.flatnonzero(held)
        c = _columns(q_map)
        if len(use) == 0 or c.shape[1] == 0:
            return np.zeros(c.shape[1], np.int64), np.zeros(c.shape[1], bool)
        o = self._origins[use]
        # (J, M) offsets from each sweep's origin: subtracted in float64, then float32
        dx = (c[0][None, :] - o[:, 0:1]).astype(_F)
        dy = (c[1][None, :] - o[:, 1:2]).astype(_F)
        dz = (c[2][None, :] - o[:, 2:3]).astype(_F)
        pix, rng = self.grid.project(dx, dy, dz)
        pix += (use * self.grid.pixels)[:, None]
        scan = self._images.ravel()[pix]
        margin = rng * _F(margin_per_m) + _F(margin_m)
        free = (scan > rng + margin).sum(axis=0)
        veto = np.zeros(c.shape[1], bool)
        if veto_s > 0:
            mine = self._stamps[(self._sweeps == exclude)]
            t0 = int(mine[0]) if len(mine) else int(np.median(self._stamps[use]))
            far = np.flatnonzero(np.abs(self._stamps[use] - t0) >= veto_s * 1e9)
            ask = np.flatnonzero(free >= veto_min_free) if veto_min_free > 0 else slice(None)
            if len(far):
                own = self._raw.ravel()[pix[far][:, ask]]
                near = np.abs(own - rng[far][:, ask]) <= margin[far][:, ask]
                veto[ask] = np.any((own > 0) & near, axis=0)
        return free, veto
