"""The scene's memory as a detection cue: was a cluster's space occupied, or seen free, before?

A sweep's classifier looks at one cluster's shape; the pipeline also knows every sweep's pose.
Trunks, bushes and rocks stay where they were, persons and trolleys move. :class:`SceneMemory`
keeps, in ``map``, the range images of a few past sweeps (one every ``interval_s`` over the last
``history_s``; :class:`rugslam.mapping.visibility.RangeImage`: map-aligned about the past
sensor origin, nearest return per pixel, 3x3 minimum so that only a place whose surrounding rays
all went further counts as seen free). Each cluster of the current sweep is projected into each
past image from that image's own origin (exact parallax: the past pose, not the current one),
and each of its points is, for that past sweep:

- **seen free**: the past range in its direction is farther than the point by more than
  ``free_margin_m + free_margin_per_m * range``: a past ray passed through the place and hit
  something behind it, so the place was empty then;
- **occupied**: the past range is not farther (seen free) and at most ``occupied_margin_m``
  nearer than the point's: the past sweep saw a surface there (or the near side of the same
  trunk, seen from another pose);
- neither (occluded, or no return around): no evidence. New static structure coming into view
  was occluded before (a nearer past range), so it never shows motion.

Per cluster (at most ``max_points`` of its points, evenly spread):

- **static evidence**: no held sweep saw more than ``static_max_free_share`` of it free, and a
  sweep at least ``static_min_age_s`` old saw at least ``static_min_occupied_share`` of it
  occupied. The age is longer than an actor's stop (the simulator's actors stop 1-4 s), so a
  person who stopped was still elsewhere, or seen through, in that older sweep;
- **motion evidence**: ``motion_min_sweeps`` sweeps ``motion_min_age_s`` to ``motion_max_age_s``
  old saw at least ``motion_min_share`` of it free (the object moved into previously empty
  space), and no sweep ``motion_veto_age_s`` or older saw ``motion_veto_share`` of it occupied.

:class:`ContextDetector` uses both: person / trolley clusters with static evidence become
clutter (unless a moved confirmed track predicts them: :class:`MovedTracks`), and clutter
clusters with motion evidence and an object's size come out as class ``other``. Cost: the image
of every ``interval_s``-th sweep, and one batched projection of the tested points (actor
candidates, and clutter big enough for ``other``) into all held images per sweep.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from rugslam.config import DetectionConfig, SceneContextConfig
from rugslam.geometry import transform_points
from rugslam.mapping.visibility import RangeImage
from rugslam.objects.detection.classifier import CLASS_NAMES
from rugslam.objects.detection.lidar import LidarDetector, SweepClusters, detections_of, other_detections
from rugslam.types import NS_PER_S, Detection, TrackReport

_CLUTTER = len(CLASS_NAMES) - 1


@dataclass
class ClusterEvidence:
    """Per cluster of one sweep and held past sweep, the share of its tested points seen free / occupied."""

    free: np.ndarray  # (C, J) share of the cluster's tested points past sweep j saw free
    occupied: np.ndarray  # (C, J) share past sweep j saw occupied
    ages_s: np.ndarray  # (J,) s, how long before the current sweep each past sweep was

    @staticmethod
    def none(n: int) -> ClusterEvidence:
        return ClusterEvidence(np.zeros((n, 0)), np.zeros((n, 0)), np.zeros(0))

    def __len__(self) -> int:
        return int(self.free.shape[0])

    def _most(self, share: np.ndarray, min_age_s: float, max_age_s: float = np.inf) -> np.ndarray:
        """(C,) the largest share over the past sweeps ``min_age_s`` to ``max_age_s`` old (0 if none)."""
        use = (self.ages_s >= min_age_s) & (self.ages_s <= max_age_s)
        return share[:, use].max(axis=1) if np.any(use) else np.zeros(len(self))

    def static(self, cfg: SceneContextConfig) -> np.ndarray:
        """(C,) bool: no past sweep saw more than ``static_max_free_share`` of the cluster free and a
        sweep at least ``static_min_age_s`` old saw ``static_min_occupied_share`` of it occupied."""
        never_free = self._most(self.free, 0.0) <= cfg.static_max_free_share
        return never_free & (self._most(self.occupied, cfg.static_min_age_s) >= cfg.static_min_occupied_share)

    def moving(self, cfg: SceneContextConfig) -> np.ndarray:
        """(C,) bool: ``motion_min_sweeps`` sweeps ``motion_min_age_s`` to ``motion_max_age_s`` old
        saw ``motion_min_share`` of the cluster free, and none at least ``motion_veto_age_s`` old
        saw ``motion_veto_share`` of it occupied.

        Why the veto: a thin plant or a post that one sweep's beams happened to miss looks seen
        through; another sweep hit it where it is. A mover was somewhere else in the older sweeps.
        Why the upper age: older sweeps saw today's near places from farther, where their beams
        are sparse and pass beside a thin plant; a mover shows within a second or two."""
        window = (self.ages_s >= cfg.motion_min_age_s) & (self.ages_s <= cfg.motion_max_age_s)
        free = np.sum(self.free[:, window] >= cfg.motion_min_share, axis=1) >= cfg.motion_min_sweeps
        return free & (self._most(self.occupied, cfg.motion_veto_age_s) < cfg.motion_veto_share)


def sample_cluster_points(
    labels: np.ndarray, n_clusters: int, max_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``max_points`` points of each cluster, evenly spread over its points in input order.

    ``labels`` (N,) cluster of each point, -1 none. Returns the point indices (S,) and their
    cluster (S,), grouped by cluster."""
    idx = np.flatnonzero(labels >= 0)
    if len(idx) == 0 or n_clusters == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    idx = idx[np.argsort(labels[idx], kind="stable")]
    counts = np.bincount(labels[idx], minlength=n_clusters)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    take = np.minimum(counts, max_points)
    seg = np.repeat(np.arange(n_clusters), take)
    j = np.arange(len(seg)) - np.repeat(np.cumsum(take) - take, take)  # rank within the cluster
    pos = starts[seg] + (j * counts[seg]) // np.maximum(take[seg], 1)
    return idx[pos], seg


class SceneMemory:
    """Range images of recent sweeps in ``map`` and the evidence they give about new clusters."""

    def __init__(self, cfg: SceneContextConfig | None = None) -> None:
        self.cfg = cfg or SceneContextConfig()
        keep = int(np.ceil(self.cfg.history_s / self.cfg.interval_s)) + 1
        self.images: deque[tuple[int, RangeImage]] = deque(maxlen=keep)  # (stamp_ns, image), oldest first
        self._stack: np.ndarray | None = None  # (J, pixels) the held images, flat (rebuilt on change)

    def __len__(self) -> int:
        return len(self.images)

    def remember(self, xyz: np.ndarray, T_map_lidar: np.ndarray, stamp_ns: int) -> bool:
        """Hold this sweep's image (points (N, 3) m in the lidar frame at pose ``T_map_lidar``) if
        ``interval_s`` has passed since the last one held; True if it was held."""
        if self.images and (stamp_ns - self.images[-1][0]) < self.cfg.interval_s * NS_PER_S * 0.999:
            return False
        pts = transform_points(T_map_lidar, xyz)
        self.images.append((int(stamp_ns), RangeImage(pts, T_map_lidar, self.cfg.resolution_deg)))
        self._stack = None
        return True

    def evidence(
        self,
        xyz: np.ndarray,
        labels: np.ndarray,
        n_clusters: int,
        T_map_lidar: np.ndarray,
        stamp_ns: int,
        test: np.ndarray | None = None,
    ) -> ClusterEvidence:
        """Evidence per cluster of the current sweep: points (N, 3) m in the lidar frame, their
        cluster ``labels`` (N,) (-1 none), the sweep's pose and stamp (held images that are not
        older than it are left out, so remembering first changes nothing). ``test`` (C,) bool:
        the clusters to test (default all; the others get no evidence), for speed."""
        c = self.cfg
        use = np.array([t < stamp_ns for t, _ in self.images], bool)
        if not np.any(use) or n_clusters == 0:
            return ClusterEvidence.none(n_clusters)
        labels = np.asarray(labels)
        if test is not None:
            tested_cluster = np.asarray(test, bool)[np.maximum(labels, 0)]
            labels = np.where((labels >= 0) & tested_cluster, labels, -1)
        idx, seg = sample_cluster_points(labels, n_clusters, c.max_points)
        q = transform_points(T_map_lidar, np.asarray(xyz)[idx])
        if self._stack is None:
            self._stack = np.stack([im.image.ravel() for _, im in self.images])
        held = np.flatnonzero(use)
        grid = self.images[0][1].grid
        origins = np.array([self.images[j][1].origin for j in held])
        # (J, M) offsets from each past sensor origin: every past sweep in one batch
        dx, dy, dz = ((q[:, k][None, :] - origins[:, k][:, None]).astype(np.float32) for k in range(3))
        pix, rng = grid.project(dx, dy, dz)
        scan = self._stack.ravel()[pix + (held * self._stack.shape[1])[:, None]]  # 0: no ray around returned
        known = scan > 0
        seen_free = known & (scan > rng + np.float32(c.free_margin_m) + np.float32(c.free_margin_per_m) * rng)
        # occupied: a return about where the point is, or a little nearer (the same trunk's
        # near side seen from another pose), neither seen through nor hidden far behind
        seen_there = known & ~seen_free & (scan >= rng - np.float32(c.occupied_margin_m))
        tested = np.maximum(np.bincount(seg, minlength=n_clusters), 1)
        j = np.repeat(np.arange(len(held)), len(seg))
        key = np.tile(seg, len(held)) * len(held) + j
        shape = (n_clusters, len(held))
        n = n_clusters * len(held)
        free = np.bincount(key, seen_free.ravel(), n).reshape(shape) / tested[:, None]
        occupied = np.bincount(key, seen_there.ravel(), n).reshape(shape) / tested[:, None]
        ages = np.array([(stamp_ns - self.images[k][0]) / NS_PER_S for k in held])
        return ClusterEvidence(free, occupied, ages)


class MovedTracks:
    """Confirmed tracks that have moved: a cluster they predict keeps its class when it stands still.

    Why: static evidence needs a sweep older than a stop, but a person who stands longer (a
    user's bag) would lose its detections and then its track. A track whose reported centre has
    been at least ``moved_m`` from where it was first reported is an object, not a trunk; the
    clusters within ``exempt_m`` of its centre predicted to the sweep are exempt from the static
    rule. A trunk that the classifier calls a person never moves, so it earns no exemption.
    """

    def __init__(self, moved_m: float, exempt_m: float) -> None:
        self.moved_m, self.exempt_m = moved_m, exempt_m
        self.first: dict[int, np.ndarray] = {}  # id -> first reported xy (m, map)
        self.has_moved: set[int] = set()
        self.report: TrackReport | None = None

    def update(self, report: TrackReport | None) -> None:
        """Read the tracker's latest report (boxes in ``map``)."""
        self.report = report
        if report is None:
            return
        for i, xy in zip(report.ids.tolist(), report.boxes[:, :2], strict=True):
            first = self.first.setdefault(int(i), xy.copy())
            if float(np.hypot(*(xy - first))) >= self.moved_m:
                self.has_moved.add(int(i))

    def exempt(self, centres_map: np.ndarray, stamp_ns: int) -> np.ndarray:
        """(C,) bool: cluster centres (C, 3) m in ``map`` within ``exempt_m`` of a moved track's
        centre predicted to ``stamp_ns`` with its velocity."""
        out = np.zeros(len(centres_map), bool)
        r = self.report
        if r is None or len(r.ids) == 0 or len(centres_map) == 0:
            return out
        moved = np.isin(r.ids, np.fromiter(self.has_moved, np.int64, len(self.has_moved)))
        if not np.any(moved):
            return out
        dt = (stamp_ns - r.stamp_ns) / NS_PER_S
        pred = r.boxes[moved, :2] + r.velocities[moved, :2] * dt
        d = np.linalg.norm(centres_map[:, None, :2] - pred[None, :, :], axis=-1)
        return np.any(d <= self.exempt_m, axis=1)


@dataclass
class ContextResult:
    """One sweep's clusters after the context: classes changed, movers marked, and why."""

    found: SweepClusters  # probabilities with static-evidence actors turned to clutter
    moved: np.ndarray  # (C,) bool, clutter clusters that come out as class "other"
    evidence: ClusterEvidence
    demoted: np.ndarray  # (C,) bool, person / trolley clusters turned to clutter
    exempt: np.ndarray  # (C,) bool, clusters a moved track predicts (kept as classified)


class ContextDetector:
    """A :class:`LidarDetector` that also reads the scene's memory (needs each sweep's pose).

    Per sweep: cluster and classify; the evidence of the held past sweeps per cluster; person /
    trolley clusters with static evidence become clutter unless a moved confirmed track predicts
    them; clutter clusters with motion evidence, at least ``other_min_points`` points and a
    longest side of at most ``cfg.context.other_max_length_m`` become class ``other`` (with
    ``report_other``); then this sweep is remembered (one every ``interval_s``).
    """

    def __init__(self, cfg: DetectionConfig | None = None, detector: LidarDetector | None = None) -> None:
        self.cfg = cfg or DetectionConfig()
        self.detector = detector or LidarDetector(self.cfg)
        c = self.cfg.context
        self.memory = SceneMemory(c)
        self.tracks = MovedTracks(c.track_moved_m, c.track_exempt_m)

    def update_tracks(self, report: TrackReport | None) -> None:
        """The tracker's report of the previous sweep (boxes in ``map``), for the exemption."""
        self.tracks.update(report)

    def classify(self, xyz: np.ndarray, stamp_ns: int, T_map_lidar: np.ndarray) -> ContextResult:
        """Clusters of points (N, 3) m in the lidar frame of the sweep at ``T_map_lidar``, in context."""
        xyz = np.asarray(xyz, float).reshape(-1, 3)
        return self.apply(self.detector.detect_clusters(xyz), xyz, stamp_ns, T_map_lidar)

    def apply(
        self, found: SweepClusters, xyz: np.ndarray, stamp_ns: int, T_map_lidar: np.ndarray
    ) -> ContextResult:
        """The context on a sweep's clusters ``found`` (of its points xyz (N, 3) m, lidar frame);
        then the sweep is remembered. Call once per sweep, in time order."""
        c = self.cfg.context
        cls = np.argmax(found.probs, axis=1) if len(found) else np.zeros(0, np.int64)
        actor = cls != _CLUTTER
        size_ok = np.max(found.boxes[:, 4:6], axis=1, initial=0.0) <= c.other_max_length_m
        # only the clusters a rule can change are tested: actor candidates (static rule) and
        # clutter big enough to be reported as "other" (motion rule)
        candidate = (cls == _CLUTTER) & size_ok & (found.counts >= self.cfg.other_min_points) & c.report_other
        ev = self.memory.evidence(xyz, found.labels, len(found), T_map_lidar, stamp_ns, actor | candidate)
        self.memory.remember(xyz, T_map_lidar, stamp_ns)
        static = ev.static(c)
        exempt = np.zeros(len(found), bool)
        if np.any(actor & static):
            centres = transform_points(T_map_lidar, found.boxes[:, :3])
            exempt = self.tracks.exempt(centres, stamp_ns)
        demoted = actor & static & ~exempt
        probs = found.probs.copy()
        probs[demoted] = 0.0
        probs[demoted, _CLUTTER] = 1.0
        moved = ev.moving(c) & ~static & candidate
        out = SweepClusters(found.boxes, probs, found.counts, found.labels)
        return ContextResult(out, moved, ev, demoted, exempt)

    def detect(
        self, xyz: np.ndarray, stamp_ns: int, T_map_lidar: np.ndarray, min_score: float | None = None
    ) -> list[Detection]:
        """Person, trolley and ``other`` detections (boxes in the lidar frame) of one sweep; person
        and trolley scoring at least ``min_score`` (default: the detector's operating score)."""
        xyz = np.asarray(xyz, float).reshape(-1, 3)
        return self.detections(self.detector.detect_clusters(xyz), xyz, stamp_ns, T_map_lidar, min_score)

    def detections(
        self,
        found: SweepClusters,
        xyz: np.ndarray,
        stamp_ns: int,
        T_map_lidar: np.ndarray,
        min_score: float | None = None,
    ) -> list[Detection]:
        """:meth:`detect` from the sweep's clusters ``found``, made already (of its points xyz (N, 3)
        m, lidar frame): the context (:meth:`apply`), then the detections."""
        r = self.apply(found, xyz, stamp_ns, T_map_lidar)
        kept = detections_of(r.found, stamp_ns, self.detector.min_score if min_score is None else min_score)
        return kept + other_detections(stamp_ns, r.found, r.moved, self.cfg.other_min_points)
