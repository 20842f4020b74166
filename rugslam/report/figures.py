"""The report's pictures, drawn with matplotlib (Agg) into PNG bytes.

Maps are drawn top-down as rasters (the highest point of each cell, coloured by its height),
not as scatter plots: a raster costs the same for a million points as for a thousand and
shows every point, so nothing is subsampled away. Positions are metres in ``map``.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

from rugslam.types import TrackedObject, class_name

#: px across the widest map raster: enough detail for 0.2 m voxels over ~150 m
RASTER_PX = 900
#: m, smallest raster cell (the maps' export voxel)
MIN_CELL_M = 0.2
#: s of history drawn behind each track in the tracks figure
HISTORY_S = 3.0
#: m around the robot and its tracks in each tracks panel
TRACK_MARGIN_M = 6.0

CLASS_COLOURS = {"person": "#e6550d", "trolley": "#3182bd"}
OTHER_COLOUR = "#756bb1"


def _pyplot():
    """matplotlib's pyplot on the Agg backend (no display; imported only when drawing)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def png_bytes(fig) -> bytes:
    """The figure as PNG bytes (and closed, so figures do not pile up in memory)."""
    plt = _pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, bbox_inches="tight", pad_inches=0.08)
    plt.close(fig)
    return buf.getvalue()


# ---------------------------------------------------------------------------------------
# top-down rasters


@dataclass
class Extent:
    """An axis-aligned window of the ground plane, metres in ``map``."""

    x0: float
    x1: float
    y0: float
    y1: float

    @staticmethod
    def of(xy: np.ndarray, margin_m: float = 0.0) -> Extent:
        xy = np.asarray(xy, float).reshape(-1, 2)
        if len(xy) == 0:
            return Extent(-1.0, 1.0, -1.0, 1.0)
        lo, hi = xy.min(0) - margin_m, xy.max(0) + margin_m
        hi = np.maximum(hi, lo + 1e-3)  # a window of one point still has an area
        return Extent(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))

    def union(self, o: Extent) -> Extent:
        return Extent(min(self.x0, o.x0), max(self.x1, o.x1), min(self.y0, o.y0), max(self.y1, o.y1))

    def square(self) -> Extent:
        """The smallest square around this window, same centre (panels keep metres equal)."""
        half = max(self.x1 - self.x0, self.y1 - self.y0) / 2
        cx, cy = (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2
        return Extent(cx - half, cx + half, cy - half, cy + half)

    def inside(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy).reshape(-1, 2)
        return (xy[:, 0] >= self.x0) & (xy[:, 0] <= self.x1) & (xy[:, 1] >= self.y0) & (xy[:, 1] <= self.y1)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.x0, self.x1, self.y0, self.y1


def height_raster(points: np.ndarray, extent: Extent, px: int = RASTER_PX) -> np.ndarray:
    """(H, W) the highest z (m) of ``points`` (N, 3) in each cell of ``extent``, NaN where
    empty; row 0 is the window's lowest y (draw with ``origin='lower'``)."""
    cell = max((extent.x1 - extent.x0) / px, (extent.y1 - extent.y0) / px, MIN_CELL_M)
    w = max(1, int(math.ceil((extent.x1 - extent.x0) / cell)))
    h = max(1, int(math.ceil((extent.y1 - extent.y0) / cell)))
    img = np.full(h * w, -np.inf)
    pts = np.asarray(points, float).reshape(-1, 3)
    pts = pts[extent.inside(pts[:, :2]) & np.isfinite(pts).all(1)]
    if len(pts):
        ix = np.clip(((pts[:, 0] - extent.x0) / cell).astype(np.int64), 0, w - 1)
        iy = np.clip(((pts[:, 1] - extent.y0) / cell).astype(np.int64), 0, h - 1)
        np.maximum.at(img, iy * w + ix, pts[:, 2])
    img[~np.isfinite(img)] = np.nan
    return img.reshape(h, w)


def _draw_raster(ax, points: np.ndarray, extent: Extent, cmap: str, vmin: float, vmax: float, **kw):
    img = height_raster(points, extent)
    return ax.imshow(img, origin="lower", extent=extent.bounds, cmap=cmap, vmin=vmin, vmax=vmax,
                     interpolation="nearest", **kw)  # fmt: skip


def _height_range(points: np.ndarray) -> tuple[float, float]:
    """The 1st-99th percentile of the points' heights (m): a few tall trees do not wash out the rest."""
    z = np.asarray(points).reshape(-1, 3)[:, 2]
    z = z[np.isfinite(z)]
    if len(z) == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(z, [1, 99])
    return float(lo), float(max(hi, lo + 0.5))


def _metres(ax) -> None:
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


# ---------------------------------------------------------------------------------------
# the figures


def trajectory_figure(static_map: np.ndarray, positions: np.ndarray, margin_m: float = 25.0) -> bytes:
    """The trajectory (N, 3) from above over the static map (grey, lighter is higher)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.6, 6.6), dpi=110)
    extent = Extent.of(positions[:, :2], margin_m).square()
    lo, hi = _height_range(static_map[extent.inside(static_map[:, :2])] if len(static_map) else static_map)
    im = _draw_raster(ax, static_map, extent, "Greys_r", lo, hi, alpha=0.9)
    ax.set_facecolor("#1b1b1b")
    ax.plot(positions[:, 0], positions[:, 1], "-", color="#ff3b30", lw=2.2, label="trajectory (lidar)")
    ax.plot(*positions[0, :2], "o", color="#34c759", ms=9, mec="white", label="start")
    ax.plot(*positions[-1, :2], "s", color="#ffcc00", ms=9, mec="black", label="end")
    ax.set_xlim(extent.x0, extent.x1)
    ax.set_ylim(extent.y0, extent.y1)
    _metres(ax)
    ax.legend(loc="upper left", bbox_to_anchor=(1.22, 1.0), framealpha=0.9)
    fig.colorbar(im, ax=ax, shrink=0.8, label="map height (m)")
    return png_bytes(fig)


def removed_points(raw_map: np.ndarray, static_map: np.ndarray, voxel_m: float = MIN_CELL_M) -> np.ndarray:
    """The raw map's points whose voxel the clean map lacks: what was removed as moving."""
    from rugslam.geometry import voxel_keys

    if len(raw_map) == 0:
        return raw_map.reshape(0, 3)
    clean = np.unique(voxel_keys(static_map, voxel_m)) if len(static_map) else np.zeros(0, np.int64)
    return raw_map[~np.isin(voxel_keys(raw_map, voxel_m), clean)]


def maps_figure(raw_map: np.ndarray, static_map: np.ndarray, positions: np.ndarray) -> bytes:
    """The raw map beside the clean map, top-down, coloured by height on one scale; what was
    removed is marked on the raw map."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13.0, 6.2), dpi=100, sharex=True, sharey=True)
    both = raw_map if len(raw_map) else static_map
    # the window that holds most of the map: far, sparse returns would shrink the rest to a dot
    core = np.percentile(both[:, :2], [2.5, 97.5], axis=0) if len(both) else np.zeros((2, 2))
    extent = Extent.of(core, 5.0).union(Extent.of(positions[:, :2], 5.0)).square()
    lo, hi = _height_range(both)
    removed = removed_points(raw_map, static_map)
    im = None
    for ax, points, title in (
        (axes[0], raw_map, f"raw map: {len(raw_map):,} points"),
        (axes[1], static_map, f"clean map: {len(static_map):,} points"),
    ):
        im = _draw_raster(ax, points, extent, "viridis", lo, hi)
        ax.set_facecolor("#f0f0f0")
        ax.plot(positions[:, 0], positions[:, 1], "-", color="white", lw=1.2)
        ax.set_title(title)
        _metres(ax)
    if len(removed):
        axes[0].scatter(removed[:, 0], removed[:, 1], s=1.5, c="#ff2d55", lw=0, alpha=0.9,
                        label=f"removed as moving: {len(removed):,}")  # fmt: skip
        axes[0].legend(loc="upper right", markerscale=6, framealpha=0.9)
    axes[0].set_xlim(extent.x0, extent.x1)
    axes[0].set_ylim(extent.y0, extent.y1)
    fig.colorbar(im, ax=axes, shrink=0.85, label="height (m), highest point per cell")
    return png_bytes(fig)


@dataclass
class Moment:
    """One panel of the tracks figure: a sweep, the robot there, its tracks and their futures."""

    stamp_ns: int
    robot: np.ndarray  # (4, 4) T_map_lidar
    objects: list[TrackedObject]
    histories: dict[int, np.ndarray]  # track id -> (K, 2) past centres, oldest first, ending now
    futures: dict[int, np.ndarray]  # track id -> (F, 2) predicted centres


def _box_corners(obj: TrackedObject) -> np.ndarray:
    """(5, 2) the box's outline on the ground, closed."""
    c, s = math.cos(obj.box.yaw), math.sin(obj.box.yaw)
    length, width = float(obj.box.size[0]), float(obj.box.size[1])
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]]) * [length / 2, width / 2]
    return local @ np.array([[c, s], [-s, c]]) + obj.box.center[:2]


def _class_label(class_id: int) -> str:
    try:
        return class_name(class_id)
    except ValueError:
        return "other"


def tracks_figure(static_map: np.ndarray, moments: list[Moment], t0_ns: int) -> bytes:
    """Figure 1 of the paper, per moment: the map around the robot, each track's history
    (solid), current box, predicted future (dashed, dots every 0.5 s) and class label."""
    plt = _pyplot()
    n = len(moments)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 5.4), dpi=100, squeeze=False)
    for ax, m in zip(axes[0], moments, strict=True):
        pieces = [m.robot[:2, 3][None]]
        pieces += [h for h in m.histories.values()] + [f for f in m.futures.values()]
        pieces += [o.box.center[:2][None] for o in m.objects]
        extent = Extent.of(np.concatenate(pieces), TRACK_MARGIN_M).square()
        near = static_map[extent.inside(static_map[:, :2])] if len(static_map) else static_map
        lo, hi = _height_range(near)
        _draw_raster(ax, near, extent, "Greys", lo - 0.3 * (hi - lo), hi, alpha=0.55)
        heading = m.robot[:2, 0] * 2.0
        ax.arrow(*m.robot[:2, 3], *heading, width=0.25, color="black", length_includes_head=True)
        ax.plot(*m.robot[:2, 3], "o", color="black", ms=7)
        for obj in m.objects:
            name = _class_label(obj.class_id)
            colour = CLASS_COLOURS.get(name, OTHER_COLOUR)
            hist = m.histories.get(obj.track_id)
            if hist is not None and len(hist) > 1:
                ax.plot(hist[:, 0], hist[:, 1], "-", color=colour, lw=2.0, alpha=0.85)
            corners = _box_corners(obj)
            ax.fill(corners[:, 0], corners[:, 1], color=colour, alpha=0.35)
            ax.plot(corners[:, 0], corners[:, 1], "-", color=colour, lw=1.6)
            fut = m.futures.get(obj.track_id)
            if fut is not None and len(fut):
                path = np.vstack([obj.box.center[:2], fut])
                ax.plot(path[:, 0], path[:, 1], "--", color=colour, lw=1.6)
                ax.plot(fut[4::5, 0], fut[4::5, 1], ".", color=colour, ms=5)
                ax.plot(*fut[-1], "x", color=colour, ms=7, mew=2)
            label_box = {"boxstyle": "round,pad=0.15", "fc": "white", "ec": colour, "alpha": 0.85}
            ax.annotate(f"{name} {obj.track_id}", obj.box.center[:2], xytext=(6, 6),
                        textcoords="offset points", fontsize=8, weight="bold", bbox=label_box)  # fmt: skip
        ax.set_xlim(extent.x0, extent.x1)
        ax.set_ylim(extent.y0, extent.y1)
        plural = "" if len(m.objects) == 1 else "s"
        ax.set_title(f"t = {(m.stamp_ns - t0_ns) / 1e9:.1f} s, {len(m.objects)} track{plural}")
        _metres(ax)
    handles = [
        plt.Line2D([], [], color="grey", lw=2, label=f"history ({HISTORY_S:g} s)"),
        plt.Line2D([], [], color="grey", lw=1.6, ls="--", marker=".", label="predicted future"),
        plt.Line2D([], [], color="black", marker="o", lw=0, label="robot (lidar)"),
        *[plt.Line2D([], [], color=c, lw=6, alpha=0.5, label=k) for k, c in CLASS_COLOURS.items()],
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False,
               bbox_to_anchor=(0.5, -0.04))  # fmt: skip
    return png_bytes(fig)


def timing_figure(stages: list[str], ms: np.ndarray, rate_hz: float | None) -> bytes:
    """Per-stage time: (left) stacked per sweep, (right) mean and max per stage, against the
    sensor's period. ``ms`` is (sweeps, stages)."""
    plt = _pyplot()
    fig, (ax0, ax1) = plt.subplots(
        1, 2, figsize=(13.0, 4.6), dpi=100, gridspec_kw={"width_ratios": [1.6, 1], "wspace": 0.28}
    )
    cmap = plt.get_cmap("tab10")
    colours = [cmap(i % 10) for i in range(len(stages))]
    x = np.arange(len(ms))
    ax0.stackplot(x, ms.T, labels=stages, colors=colours, alpha=0.9)
    budget = 1e3 / rate_hz if rate_hz else None
    if budget:
        ax0.axhline(budget, color="black", ls="--", lw=1.2, label=f"real time ({budget:.0f} ms)")
    ax0.set_xlabel("sweep")
    ax0.set_ylabel("ms")
    ax0.set_xlim(0, max(len(ms) - 1, 1))
    ax0.set_title("time per sweep, by stage")
    ax0.legend(loc="upper left", ncol=3, fontsize=8, framealpha=0.9)
    mean, peak = ms.mean(0), ms.max(0)
    y = np.arange(len(stages))[::-1]
    ax1.barh(y, mean, color=colours, alpha=0.9)
    ax1.errorbar(mean, y, xerr=[np.zeros_like(mean), peak - mean], fmt="none", ecolor="grey", capsize=3)
    for yi, m in zip(y, mean, strict=True):
        ax1.text(m, yi, f" {m:.1f}", va="center", fontsize=8)
    ax1.set_yticks(y, stages)
    ax1.set_xlabel("ms per sweep: mean (bar), max (whisker)")
    ax1.set_title(f"mean {ms.sum(1).mean():.0f} ms per sweep")
    return png_bytes(fig)
