"""Ground segmentation of one lidar sweep on rugged terrain: slopes, ditches and bumps.

:class:`LocalGround` (the default) works on an xy grid around the sensor. Each cell keeps its
lowest point; the ground surface is the largest surface below those lowest points that
rises at most ``tan(max_slope)`` per metre between cells (a slope-bounded lower envelope,
the grey-scale erosion of the lowest-point grid by a cone, computed by relaxing the eight
neighbours a few times). A canopy, bush or rock top seen without the ground below it lies
far above what its neighbours allow and is cut down to the envelope; a slope, bump or
ditch that stays within the bound is followed exactly, so no plane is assumed anywhere.
Within a cell the surface is a plane fitted to the points near the envelope (least squares
from per-cell sums, all cells at once), so steep cells keep a tight height threshold.

:class:`PatchworkGround` wraps Patchwork++ (Lee, Lim, Myung, RA-L 2022; the optional
``pypatchworkpp`` package, extra ``ground``) behind the same interface, the baseline of
``tools/bench_detection.py``. Both give every point its height above the local ground, which
clustering uses to drop low clutter and canopies.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter, uniform_filter

from rugslam.config import DetectionConfig
from rugslam.errors import RugslamError

#: Relaxation rounds of the lower envelope: the surface under a canopy-only patch is filled
#: from ground up to this many cells away (8 cells of 0.5 m: patches 8 m across).
ENVELOPE_ROUNDS = 8
#: Least points a cell's plane fit needs; fewer keep the envelope height with the slope allowance.
MIN_PLANE_POINTS = 4
#: Window (cells) of the opening that follows slopes steeper than the envelope's bound.
OPENING_CELLS = 5
#: m/m, the bound (45 deg) that keeps the opening from following up wide canopies.
STEEP_SLOPE = float(np.tan(np.radians(45.0)))
#: Sub-cells per cell side whose lowest point bounds a plane seed (0.5 m cells: 0.1 m sub-cells).
FINE_CELLS = 5


@dataclass
class GroundResult:
    """Per point of a sweep: ground or not, and the height above the local ground surface."""

    ground: np.ndarray  # (N,) bool
    height: np.ndarray  # (N,) float64 m above the ground surface; +inf outside the grid


class GroundError(RugslamError):
    """A ground segmentation method is not available."""


@dataclass
class Grid:
    """A square xy grid of ``n`` x ``n`` cells of ``cell_m`` centred on the sensor."""

    cell_m: float
    n: int

    @staticmethod
    def around(range_m: float, cell_m: float) -> Grid:
        return Grid(cell_m, int(np.ceil(2 * range_m / cell_m)))

    def locate(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per point (N, 2) m: flat cell (N,), on the grid (N,) bool, offset from the cell centre (N, 2) m.

        Computed one axis at a time on contiguous copies, and the offset is the transpose of a
        (2, N) array, so ``offset[:, 0]`` and ``offset[:, 1]`` are contiguous: numpy's strided
        loops over (N, 2) columns took about twice as long, for the same numbers."""
        axes = np.array(np.asarray(xy, np.float64).T, order="C")  # (2, N)
        q = np.floor(axes * (1.0 / self.cell_m))
        offset = axes - (q + 0.5) * self.cell_m
        ij = q.astype(np.int64) + self.n // 2
        # one unsigned comparison per axis tests 0 <= i < n
        inside = (ij[0].astype(np.uint64) < self.n) & (ij[1].astype(np.uint64) < self.n)
        return np.where(inside, ij[0] * self.n + ij[1], 0), inside, offset.T


def lower_envelope(
    zmin: np.ndarray, cell_m: float, max_slope: float | np.ndarray, rounds: int = ENVELOPE_ROUNDS
) -> np.ndarray:
    """The largest surface S <= zmin that rises at most ``max_slope`` (m/m) between neighbour cells.

    ``zmin`` is (..., n, n) with +inf for empty cells; S(c) = min over cells d within ``rounds``
    steps of zmin(d) + max_slope * (chamfer distance c-d). Empty cells farther than that stay
    +inf. ``max_slope`` may be an array broadcasting against ``zmin`` (one slope per layer).
    """
    s = zmin.copy()
    step = np.asarray(max_slope, s.dtype) * s.dtype.type(cell_m)
    diag = step * s.dtype.type(np.sqrt(2.0))
    for _ in range(rounds):
        prev = s
        s = s.copy()
        # the four axis neighbours, then the four diagonal ones; slices avoid np.roll's copies
        np.minimum(s[..., 1:, :], prev[..., :-1, :] + step, out=s[..., 1:, :])
        np.minimum(s[..., :-1, :], prev[..., 1:, :] + step, out=s[..., :-1, :])
        np.minimum(s[..., :, 1:], prev[..., :, :-1] + step, out=s[..., :, 1:])
        np.minimum(s[..., :, :-1], prev[..., :, 1:] + step, out=s[..., :, :-1])
        np.minimum(s[..., 1:, 1:], prev[..., :-1, :-1] + diag, out=s[..., 1:, 1:])
        np.minimum(s[..., :-1, :-1], prev[..., 1:, 1:] + diag, out=s[..., :-1, :-1])
        np.minimum(s[..., 1:, :-1], prev[..., :-1, 1:] + diag, out=s[..., 1:, :-1])
        np.minimum(s[..., :-1, 1:], prev[..., 1:, :-1] + diag, out=s[..., :-1, 1:])
    return s


def opening(zmin: np.ndarray, size: int) -> np.ndarray:
    """Grey-scale opening (erosion then dilation, flat ``size`` x ``size`` window) of a grid with
    +inf holes: ramps of any slope survive it, protrusions narrower than the window do not.
    Cells whose window holds no point are +inf."""
    eroded = minimum_filter(zmin, size=size, mode="constant", cval=np.inf)
    eroded[np.isinf(eroded)] = -np.inf  # holes must not win the dilation
    out = maximum_filter(eroded, size=size, mode="constant", cval=-np.inf)
    out[np.isinf(out)] = np.inf
    return np.minimum(out, zmin)


def ground_surface(zmin: np.ndarray, cell_m: float, max_slope: float) -> np.ndarray:
    """The ground under a lowest-point grid (n, n) (+inf holes): the slope-bounded envelope, raised
    to the grid's opening where that stays below the envelope of a steep bound.

    The envelope cuts canopies and bushes but lags behind long slopes steeper than its bound;
    the opening follows those (a ramp of any slope survives it) while still dropping anything
    narrower than its window; the steep envelope stops the opening from keeping wide canopies.
    """
    # both envelopes in one pass over a stacked float32 grid (half the memory traffic)
    layers = np.broadcast_to(zmin.astype(np.float32), (2, *zmin.shape))
    env, steep = lower_envelope(layers, cell_m, np.array([max_slope, STEEP_SLOPE])[:, None, None])
    surface = np.maximum(env, np.minimum(opening(zmin, OPENING_CELLS), steep))
    return surface.astype(np.float64)


def _cell_planes(
    cell: np.ndarray, offset: np.ndarray, z: np.ndarray, n_cells: int
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares planes z = a + b dx + c dy per cell, (dx, dy) = ``offset`` from the cell centre.

    Returns (n_cells, 3) coefficients and the (n_cells,) bool mask of cells that got a plane.
    """
    dx, dy = offset[:, 0], offset[:, 1]
    weights = (None, dx, dy, dx * dx, dx * dy, dy * dy, z, dx * z, dy * z)
    n, sx, sy, sxx, sxy, syy, sz, sxz, syz = (np.bincount(cell, w, n_cells) for w in weights)
    ok = np.flatnonzero(n >= MIN_PLANE_POINTS)
    n, sx, sy, sxx, sxy, syy = n[ok], sx[ok], sy[ok], sxx[ok], sxy[ok], syy[ok]
    # a small ridge on the tilt keeps cells whose points lie on one line solvable (and flat)
    ridge = 1e-3 * n
    A = np.stack([n, sx, sy, sx, sxx + ridge, sxy, sy, sxy, syy + ridge], -1).reshape(-1, 3, 3)
    b = np.stack([sz[ok], sxz[ok], syz[ok]], -1)[..., None]
    coef = np.zeros((n_cells, 3))
    coef[ok] = np.linalg.solve(A, b)[..., 0]
    has = np.zeros(n_cells, bool)
    has[ok] = True
    return coef, has


@dataclass
class GroundOptions:
    """How the per-cell surface is refined (see :func:`ground_from_surface`)."""

    max_slope: float  # m/m, steepest rise the surface may follow
    ground_height_m: float  # m, points this close above the surface are ground
    slope_seeds: bool = True  # plane seeds bounded by the slope from their sub-cell's lowest point
    fill_cells: int = 0  # cells, half width of the window a standing object's cell borrows from; 0 = off
    fill_rise_m: float = 0.2  # m, a cell's own surface this far above the borrowed one is replaced
    band_m: tuple[float, float] = (0.1, 2.5)  # m, heights above the ground that are clustered


def fine_lowest(
    z: np.ndarray, cell: np.ndarray, offset: np.ndarray, cell_m: float, n_cells: int
) -> np.ndarray:
    """(M,) m, the lowest z among the points in each point's sub-cell (``FINE_CELLS`` x ``FINE_CELLS``
    sub-cells per cell): what lies right below a point, where ground cannot rise steeply."""
    sub = np.clip(((offset + cell_m / 2) * (FINE_CELLS / cell_m)).astype(np.int64), 0, FINE_CELLS - 1)
    key = (cell * FINE_CELLS + sub[:, 0]) * FINE_CELLS + sub[:, 1]
    low = np.full(n_cells * FINE_CELLS * FINE_CELLS, np.inf, np.float32)
    np.minimum.at(low, key, z.astype(np.float32))
    return low[key].astype(np.float64)


def _window_planes(
    value: np.ndarray, weight: np.ndarray, cell_m: float, half: int, where: np.ndarray
) -> tuple[np.ndarray, ...]:
    """At the flat cells ``where`` of an (n, n) grid, the least-squares plane through the weighted
    ``value`` of the cells within ``half`` cells (a square window): its height at the cell's
    centre (m), its slopes along the two grid axes (m/m), and whether the window held at least
    3 weighted cells.

    Sums over the window come from box filters, taken in coordinates relative to each centre; a
    small ridge on the tilt keeps windows whose cells lie on one line (a single far lidar ring)
    flat across it. Only the asked cells' 3 x 3 systems are solved.
    """
    n = value.shape[0]
    size = 2 * half + 1
    u = np.arange(n, dtype=np.float64) * cell_m
    x, y = np.meshgrid(u, u, indexing="ij")
    v = np.where(weight > 0, value, 0.0)

    def window_sum(a: np.ndarray) -> np.ndarray:
        return (uniform_filter(a, size=size, mode="constant", cval=0.0) * (size * size)).ravel()[where]

    w = weight
    s0, sx, sy = window_sum(w), window_sum(w * x), window_sum(w * y)
    sxx, sxy, syy = window_sum(w * x * x), window_sum(w * x * y), window_sum(w * y * y)
    sz, sxz, syz = window_sum(w * v), window_sum(w * x * v), window_sum(w * y * v)
    xc, yc = x.ravel()[where], y.ravel()[where]
    # move the sums to each window's own centre (x - xc, y - yc)
    cx_, cy_ = sx - xc * s0, sy - yc * s0
    cxx = sxx - 2 * xc * sx + xc * xc * s0
    cyy = syy - 2 * yc * sy + yc * yc * s0
    cxy = sxy - xc * sy - yc * sx + xc * yc * s0
    cxz, cyz = sxz - xc * sz, syz - yc * sz
    ok = s0 >= 3 - 1e-9
    ridge = 0.05 * s0 * cell_m * cell_m
    A = np.stack([s0, cx_, cy_, cx_, cxx + ridge, cxy, cy_, cxy, cyy + ridge], -1).reshape(-1, 3, 3)
    b = np.stack([sz, cxz, cyz], -1)
    coef = np.zeros((len(s0), 3))
    coef[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return coef[:, 0], coef[:, 1], coef[:, 2], ok


def ground_from_surface(
    z: np.ndarray, cell: np.ndarray, offset: np.ndarray, zmin: np.ndarray, grid: Grid, opt: GroundOptions
) -> tuple[np.ndarray, np.ndarray]:
    """Ground mask and height above the surface of points on the grid (see the module doc).

    ``z`` (M,) m, ``cell`` (M,) their cells, ``offset`` (M, 2) m from the cell centres, ``zmin``
    the lowest-point grid.

    Two refinements guard an object standing in a cell against becoming ground:
    - ``slope_seeds``: a point can only seed the cell's plane if the slope bound allows it from
      the lowest point of its sub-cell (``FINE_CELLS`` per cell side, 0.1 m): a leg's points
      right above the foot cannot be ground; without this they lift the plane by up to 0.5 m
      and the object's lower half goes with it.
    - ``fill_cells``: a cell with points in the clustered band, whose own surface lies more than
      ``fill_rise_m`` above the plane through its ground-looking neighbours (cells with ground
      points and nothing in the band), takes that plane instead. At range a lidar ring rarely
      lands on the ground beside an object's feet, and the object's lowest returns were the
      cell's lowest point, so the surface sat on the object.
    """
    max_slope, gh = opt.max_slope, opt.ground_height_m
    n_cells = grid.n * grid.n
    env = ground_surface(zmin.reshape(grid.n, grid.n), grid.cell_m, max_slope).ravel()
    base = env[cell]
    # plane seeds: points within what the cell's own slope allows above its envelope
    rise = max_slope * grid.cell_m
    seed = z - base <= gh + rise * np.sqrt(2.0)
    if opt.slope_seeds:
        fine_m = grid.cell_m / FINE_CELLS
        below = fine_lowest(z, cell, offset, grid.cell_m, n_cells)
        seed &= z - below <= gh + max_slope * fine_m * np.sqrt(2.0)
    seed = np.flatnonzero(seed)
    coef, has = _cell_planes(cell[seed], _rows(offset, seed), z[seed], n_cells)
    a, b, c = (row[cell] for row in np.array(coef.T, order="C"))  # each point's plane, by coefficient
    plane = a + b * offset[:, 0] + c * offset[:, 1]
    # a plane is only trusted near the envelope (a cell of bush tops and ground fits too high)
    use_plane = has[cell] & (np.abs(plane - base) <= rise)
    height = z - np.where(use_plane, np.maximum(plane, base - gh), base)
    if opt.fill_cells > 0:
        height = _fill_standing_cells(z, cell, offset, height, env, coef, has, grid, opt)
    return height <= gh, height


def _fill_standing_cells(
    z: np.ndarray, cell: np.ndarray, offset: np.ndarray, height: np.ndarray, env: np.ndarray,
    coef: np.ndarray, has: np.ndarray, grid: Grid, opt: GroundOptions,
) -> np.ndarray:  # fmt: skip
    """Heights (M,) m with cells that stand on an object re-based on their neighbours' ground
    (``fill_cells`` of :func:`ground_from_surface`)."""
    n_cells = grid.n * grid.n
    rise = opt.max_slope * grid.cell_m
    cell_plane = has & (np.abs(coef[:, 0] - env) <= rise)
    own = np.where(cell_plane, np.maximum(coef[:, 0], env - opt.ground_height_m), env)  # at the centre
    lo, hi = opt.band_m
    n_band = np.bincount(cell[(height >= lo) & (height <= hi)], minlength=n_cells)
    n_ground = np.bincount(cell[height <= opt.ground_height_m], minlength=n_cells)
    groundlike = (n_ground > 0) & (n_band == 0)
    candidate = np.flatnonzero(n_band > 0)
    fit = np.zeros((4, n_cells))
    fit[:, candidate] = _window_planes(
        own.reshape(grid.n, grid.n), groundlike.reshape(grid.n, grid.n).astype(np.float64),
        grid.cell_m, opt.fill_cells, candidate,
    )  # fmt: skip
    centre, gx, gy, ok = fit[0], fit[1], fit[2], fit[3] > 0
    # only the points of cells with a plane to borrow (a few per cent of a sweep)
    pts = np.flatnonzero(ok[cell])
    c = cell[pts]
    # grid axis 0 is x (Grid.locate packs i * n + j with i from x)
    borrowed = centre[c] + gx[c] * offset[pts, 0] + gy[c] * offset[pts, 1]
    # per point: a cell's plane may be tilted up by the object's lowest returns on one side only
    moved = z[pts] - height[pts] - borrowed > opt.fill_rise_m
    out = height.copy()
    out[pts[moved]] = z[pts[moved]] - borrowed[moved]
    return out


def _rows(offset: np.ndarray, index: np.ndarray | slice) -> np.ndarray:
    """``offset[index]`` for (N, 2) offsets, gathered per axis so that each column of the result
    stays contiguous (see :meth:`Grid.locate`)."""
    return offset.T[:, index].T


def lowest_points(z: np.ndarray, cell: np.ndarray, n_cells: int) -> np.ndarray:
    """(n_cells,) lowest z per cell, +inf where a cell has no point."""
    zmin = np.full(n_cells, np.inf)
    np.minimum.at(zmin, cell, z)
    return zmin


def _on_grid(
    xyz: np.ndarray,
    grid: Grid,
    surface: Callable[..., tuple[np.ndarray, np.ndarray]],
) -> GroundResult:
    """``surface(index, z, cell, offset) -> (ground, height)`` on the grid's points; others are not ground."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    cell, inside, offset = grid.locate(xyz[:, :2])
    # the detector crops to the grid first: then no point needs gathering
    idx = slice(None) if inside.all() else np.flatnonzero(inside)
    ground = np.zeros(len(xyz), bool)
    height = np.full(len(xyz), np.inf)
    ground[idx], height[idx] = surface(idx, xyz[idx, 2], cell[idx], _rows(offset, idx))
    return GroundResult(ground, height)


class LocalGround:
    """The slope-bounded local lower surface (see the module doc); ``segment(xyz)`` per sweep."""

    def __init__(self, cfg: DetectionConfig | None = None) -> None:
        cfg = cfg or DetectionConfig()
        self.grid = Grid.around(cfg.ground_range_m, cfg.ground_cell_m)
        self.max_slope = float(np.tan(np.radians(cfg.ground_max_slope_deg)))
        self.ground_height_m = cfg.ground_height_m
        self.options = GroundOptions(
            self.max_slope,
            cfg.ground_height_m,
            cfg.ground_slope_seeds,
            int(round(cfg.ground_fill_m / cfg.ground_cell_m)),
            cfg.ground_fill_rise_m,
            (cfg.min_height_m, cfg.max_height_m),
        )

    def segment(self, xyz: np.ndarray) -> GroundResult:
        """Ground mask and heights above the ground of points (N, 3) m in the sensor frame."""

        def surface(_, z: np.ndarray, cell: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            zmin = lowest_points(z, cell, self.grid.n * self.grid.n)
            return ground_from_surface(z, cell, offset, zmin, self.grid, self.options)

        return _on_grid(xyz, self.grid, surface)


class PatchworkGround:
    """Patchwork++ ground points; heights above a surface built from its ground points alone."""

    def __init__(self, cfg: DetectionConfig | None = None) -> None:
        cfg = cfg or DetectionConfig()
        try:
            import pypatchworkpp
        except ImportError:
            raise GroundError(
                "ground_method 'patchwork' needs pypatchworkpp: pip install 'rugslam[ground]'"
            ) from None
        params = pypatchworkpp.Parameters()
        params.sensor_height = cfg.patchwork_sensor_height_m
        params.max_range = float(cfg.ground_range_m) * np.sqrt(2.0)
        params.verbose = False
        self._pwpp = pypatchworkpp.patchworkpp(params)
        self.grid = Grid.around(cfg.ground_range_m, cfg.ground_cell_m)
        self.max_slope = float(np.tan(np.radians(cfg.ground_max_slope_deg)))
        self.ground_height_m = cfg.ground_height_m

    def segment(self, xyz: np.ndarray) -> GroundResult:
        """Patchwork++'s ground mask; heights above the envelope of its ground points' lowest per cell."""
        xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
        # Patchwork++ reads x y z intensity; it leaves points outside its range rings unlabelled
        self._pwpp.estimateGround(np.column_stack([xyz, np.zeros(len(xyz))]))
        is_ground = np.zeros(len(xyz), bool)
        is_ground[np.asarray(self._pwpp.getGroundIndices(), np.int64)] = True
        n_cells = self.grid.n * self.grid.n

        def surface(idx: np.ndarray, z: np.ndarray, cell: np.ndarray, _) -> tuple[np.ndarray, np.ndarray]:
            mine = is_ground[idx]
            zmin = lowest_points(z[mine], cell[mine], n_cells)
            env = lower_envelope(zmin.reshape(self.grid.n, self.grid.n), self.grid.cell_m, self.max_slope)
            return mine, z - env.ravel()[cell]

        return _on_grid(xyz, self.grid, surface)


def make_ground(cfg: DetectionConfig) -> LocalGround | PatchworkGround:
    """The ground segmentation ``cfg.ground_method`` names."""
    return PatchworkGround(cfg) if cfg.ground_method == "patchwork" else LocalGround(cfg)
