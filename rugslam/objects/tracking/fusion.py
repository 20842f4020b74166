"""The paper's lidar-camera fusion tracker (Huang, Wang, Ouyang, Chen): adaptive gates and its lifecycle.

Each instance carries a constant-velocity Kalman filter over its 3D centre; its prediction
P_pre projects to p_pre in the image. Each frame three gated Hungarian assignments are made on
Euclidean costs: P_pre vs P_L (3D, m), p_pre vs p_img (px) and p_L vs p_img (px), each with the
adaptive gate theta = a * |v_xy| + b of :mod:`rugslam.objects.tracking.association`. Then the
paper's state table:

- condition 2.1 / 2.2 (tracking): an instance whose P_pre matches a lidar detection P_L is
  measured by it (with or without the image agreeing); 3 consecutive measured frames confirm it;
- condition 1 (birth): a lidar detection that matches no instance, whose p_L matches an image
  detection p_img that itself matches no instance's p_pre, starts an instance;
- condition 3 (death): an instance that matches nothing in the image nor in the lidar coasts on
  P_pre; 5 consecutive such frames delete it.

Choices where the paper is silent (documented, configurable where it matters):
- an instance matched only in the image (p_pre - p_img) is kept alive (not condition 3) but is
  not measured: its 3D state coasts and its confirmation streak does not grow;
- a box's image point (p_pre, p_L) is the centre of its projected 3D box clipped to the image,
  the same construction as an image detector's box, so a box cut by the image border is
  compared like for like (the projected 3D centre of a near car is up to 400 px from it);
- the p_L - p_img gate uses the speed of the instance that P_L matched, else zero;
- lidar-only operation (no projector) and lidar-only frames (no image): condition 1 cannot be
  tested, so any unmatched lidar detection starts an instance, and only lidar support keeps an
  instance alive. A lidar detection whose p_L falls outside the image is treated the same way;
- optionally (``lidar_birth_min_score``, off by default) a confident lidar detection may start
  an instance without the image, for image detectors that miss much;
- beyond the paper, for camera frames (each off in the paper's rule, ``None`` / ``True`` /
  ``"paper"``; the KITTI ``car`` / ``pedestrian`` defaults are chosen by leave-one-sequence-out
  cross-validation, ``tools/bench_tracking.py --cv``): ``image_birth_min_score`` starts
  image-only tracks from image detections no instance claims (:mod:`image_tracks`), whose id
  the lidar instance born on them takes over; ``report_without_image: false`` reports an
  instance only in frames an image detection supports (its reported image box is then a
  detector's box, not a projection); ``report_min_score`` hides instances whose measuring
  lidar detections score low on average; ``TrackingConfig.image_box_assignment: iou`` gives
  the matched image boxes to the reported instances by IoU with their projected 3D boxes
  (centre distances confuse a car with the one behind it); ``matching: max_weight`` makes
  every Hungarian of a class's tracks maximise the total of (gate - distance) instead of the
  number of gated pairs first (in a row of parked cars the paper's rule shifts a box or a
  detection to the neighbouring track so that one more pair matches, an identity switch each);
  ``new_track_max_speed_mps`` gives tracks measured only at birth a second, wider 3D pass
  (their velocity is still zero, and in the sensor frame a parked car passes at the ego speed);
  ``image_box_min_own_iou`` keeps an image box that some track's projected 3D box covers from a
  track whose own projection does not (a neighbour's track holding an object's box until the
  object's own track is born is an identity switch); ``image_link`` lets a lidar detection that
  no track's 3D gate took measure the unmeasured track whose p_pre matched the same image box
  as its p_L (the three associations linked through the image: otherwise a depth jump beyond
  the 3D gate starts a duplicate track, which then takes the box); ``report_occluded_frames``
  keeps reporting (with its projected box) a confirmed track that lost its image box while it
  overlaps another reported track's box, for a few frames: in a crowd the detector misses or
  merges the one behind, and a track that vanishes lets the object's id pass to its neighbour;
- the class of an instance is the majority vote of the detections that measured it;
- parameters are per class (``TrackingConfig.classes``): an instance's gates, ``min_hits`` and
  ``max_coast`` are those of its voted class, a detection's birth rule and the b of its
  p_L - p_img gate those of its own class. Association itself is class-agnostic, so a
  detection of the wrong class still measures the instance it belongs to (and votes).
Tracking runs in the world frame when the caller passes T_world_sensor, else in the sensor frame.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.geometry import transform_boxes
from rugslam.objects.tracking.association import adaptive_gate, gated_matching, pixel_distance
from rugslam.objects.tracking.image_tracks import ImageTracks
from rugslam.objects.tracking.kalman import KalmanBank
from rugslam.objects.tracking.lifecycle import Lifecycle
from rugslam.objects.tracking.projection import (
    Projector,
    box_centres_2d,
    iou_2d,
    projected_box2d,
    world_projector,
)
from rugslam.types import NS_PER_S, FrameDetections, SemanticClass, TrackReport

#: Per-class parameters as array columns (an unset birth score is +inf: never; an unset report score -inf).
PARAMS = (
    "gate_3d_a_s",
    "gate_3d_b_m",
    "gate_pre_img_a_px_s_per_m",
    "gate_pre_img_b_px",
    "gate_lidar_img_a_px_s_per_m",
    "gate_lidar_img_b_px",
    "lidar_birth_min_score",
    "min_hits",
    "max_coast",
    "report_without_image",
    "image_birth_min_score",
    "report_min_score",
    "new_track_max_speed_mps",
    "matching",
    "image_box_min_own_iou",
    "image_link",
    "report_occluded_frames",
)
_COL = {name: k for k, name in enumerate(PARAMS)}
#: IoU an image-only track's predicted box needs with an image detection to match it (unitless).
IMAGE_TRACK_MIN_IOU = 0.3
#: IoU a reported projected 3D box needs with an image box to take it (``image_box_assignment: iou``).
IMAGE_BOX_MIN_IOU = 0.1
#: Affinity added to the pair the centre-distance associations made, so IoU overrides it only clearly.
IMAGE_BOX_KEEP_BONUS = 0.2
#: IoU of a track's projected 3D box with another reported track's image box that makes it occluded.
OCCLUDER_MIN_IOU = 0.05
#: frames_without_box of a track that never had an image box.
NEVER = np.iinfo(np.int64).max // 2


def _iou_or_zero(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of image boxes, zero for rows of ``a`` that are NaN (no box)."""
    return np.where(np.isnan(a).any(axis=1)[:, None], 0.0, iou_2d(np.nan_to_num(a), b))


def _concat_reports(a: TrackReport, b: TrackReport) -> TrackReport:
    """One report of two of the same frame."""
    return TrackReport(
        a.stamp_ns,
        np.concatenate([a.ids, b.ids]),
        np.vstack([a.boxes, b.boxes]),
        np.vstack([a.velocities, b.velocities]),
        np.concatenate([a.scores, b.scores]),
        np.concatenate([a.classes, b.classes]),
        np.vstack([a.box2d, b.box2d]),
        None if a.coasting is None else np.concatenate([a.coasting, np.zeros(len(b.ids), bool)]),
    )


def _second_pass(
    rows: np.ndarray,
    cols: np.ndarray,
    dist: np.ndarray,
    gate: np.ndarray,
    weight: np.ndarray,
    low: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """3D pairs plus the second pass (not the paper's; ByteTrack, Zhang et al. 2022): the tracks
    the first pass left unmatched against the low-score detections, same distances (m) and gates.

    A low score is often a true object the classifier doubts this sweep (partly hidden, split,
    far); it keeps an existing track measured but is never trusted to start one.
    """
    if not low.any() or len(dist) == 0:
        return rows, cols
    ti = np.ones(len(dist), bool)
    ti[rows] = False
    ti, di = np.flatnonzero(ti), np.flatnonzero(low)
    if len(ti) == 0:
        return rows, cols
    r2, c2 = gated_matching(dist[np.ix_(ti, di)], gate[ti], weight[ti])
    return np.concatenate([rows, ti[r2]]), np.concatenate([cols, di[c2]])


def semantic_names(class_id: int) -> str:
    """Lower-case SemanticClass name of an id, 'default' for ids outside it."""
    try:
        return SemanticClass(class_id).name.lower()
    except ValueError:
        return "default"


class FusionTracker:
    """Track one class (or several, by vote) from lidar boxes, optionally fused with image boxes."""

    def __init__(
        self,
        cfg: TrackingConfig,
        project: Projector | None = None,
        class_names: Mapping[int, str] | None = None,
        image_class: int | None = None,
    ) -> None:
        """``project`` maps sensor-frame points to pixels; None = lidar-only operation.

        ``class_names`` maps class ids to the names of ``cfg.classes`` (default: SemanticClass names).
        ``image_class``: the class of the image detections (they carry none), for image-only
        tracks (its entry's ``image_birth_min_score``); None = no image-only tracks.
        """
        self.cfg, self.project_sensor = cfg, project
        self.class_names = class_names
        self._param_rows: dict[int, np.ndarray] = {}
        self._param_keys = np.zeros(0, np.int64)
        self._param_table = np.zeros((0, len(PARAMS)))
        self.kf = KalmanBank(
            3,
            3,
            p0=[cfg.init_pos_var_m2] * 3 + [cfg.init_vel_var_m2ps2] * 3,
            q=[cfg.process_pos_var_m2ps] * 3 + [cfg.process_vel_var_m2ps3] * 3,
            r=[cfg.meas_var_m2] * 3,
        )
        default = cfg.for_class("default")
        self.life = Lifecycle(default.min_hits, default.max_coast)
        self.shape = np.zeros((0, 4))  # yaw, l, w, h of the last measuring box
        self.image_class = image_class
        self.last_box2d = np.zeros((0, 4))  # px, each instance's last reported image box (NaN: none yet)
        self.frames_without_box = np.zeros(0, np.int64)  # camera frames since that box (NEVER: none yet)
        self.img = ImageTracks()
        self.frame_index = 0
        #: the confirmed tracks the last frame did not report for their mean score alone (the map cleans them)
        self.held_back: TrackReport | None = None
        self.last_stamp_ns: int | None = None

    # -- helpers -------------------------------------------------------------------------

    def params(self, class_ids: np.ndarray) -> np.ndarray:
        """(N, len(PARAMS)) per-class parameters of class ids (columns named by PARAMS)."""
        ids = np.asarray(class_ids, np.int64).reshape(-1)
        new = set(ids.tolist()) - set(self._param_keys.tolist())
        if new:  # first sight of a class: look its entry up once
            for c in new:
                name = self.class_names.get(c) if self.class_names is not None else semantic_names(c)
                entry = self.cfg.for_class(name or "default")
                values = [getattr(entry, k) for k in PARAMS]
                values[_COL["matching"]] = float(entry.matching == "max_weight")
                values[_COL["image_link"]] = float(entry.image_link)
                if self.project_sensor is None and entry.min_hits_without_camera is not None:
                    values[_COL["min_hits"]] = entry.min_hits_without_camera  # lidar-only operation
                if self.project_sensor is None and entry.gate_3d_b_m_without_camera is not None:
                    values[_COL["gate_3d_b_m"]] = entry.gate_3d_b_m_without_camera
                if self.project_sensor is None and entry.report_min_score_without_camera is not None:
                    values[_COL["report_min_score"]] = entry.report_min_score_without_camera
                # an unset threshold: births never pass it, reports always do
                unset = {k: -np.inf if k == "report_min_score" else np.inf for k in PARAMS}
                unset["new_track_max_speed_mps"] = unset["image_box_min_own_iou"] = np.nan
                self._param_rows[c] = np.array(
                    [unset[k] if v is None else v for k, v in zip(PARAMS, values, strict=True)], float
                )
            self._param_keys = np.array(sorted(self._param_rows), np.int64)
            self._param_table = np.array([self._param_rows[c] for c in self._param_keys.tolist()])
        if len(ids) == 0:
            return np.zeros((0, len(PARAMS)))
        return self._param_table[np.searchsorted(self._param_keys, ids)]

    def _dt(self, stamp_ns: int) -> float:
        if self.last_stamp_ns is None or stamp_ns <= self.last_stamp_ns:
            return self.cfg.frame_period_s
        return (stamp_ns - self.last_stamp_ns) / NS_PER_S

    def _image_points(self, boxes: np.ndarray, project: Projector) -> tuple[np.ndarray, np.ndarray]:
        """Centres of the boxes' clipped image boxes, and whether each box is seen at all."""
        b2 = projected_box2d(boxes, project, self.cfg.image_width_px, self.cfg.image_height_px)
        seen = ~np.isnan(b2).any(axis=1)
        seen[seen] = (b2[seen, 2] > b2[seen, 0]) & (b2[seen, 3] > b2[seen, 1])
        return box_centres_2d(np.nan_to_num(b2)), seen

    # -- one frame -------------------------------------------------------------------------

    def step(self, det: FrameDetections, T_world_sensor: np.ndarray | None = None) -> TrackReport:
        """Advance by one frame; returns the tracks reported in it."""
        dt = self._dt(det.stamp_ns)
        self.last_stamp_ns = det.stamp_ns
        boxes = det.boxes if T_world_sensor is None else transform_boxes(det.boxes, T_world_sensor)
        project = world_projector(self.project_sensor, T_world_sensor)
        use_image = project is not None and det.image_boxes is not None

        self.kf.predict(dt)
        n_trk, n_det = len(self.kf), len(boxes)
        P_pre, P_L = self.kf.x[:, :3], boxes[:, :3]
        speed = np.linalg.norm(self.kf.velocity[:, :2], axis=1)
        trk_par = self.params(self.life.classes() if n_trk else np.zeros(0, np.int64))
        det_par = self.params(det.classes)

        low = det.low if det.low is not None else np.zeros(n_det, bool)

        # pair P_pre - P_L (3D); low-score detections wait for the second pass
        trk_weight = trk_par[:, _COL["matching"]] > 0  # per track: max-weight matching (else the paper's)
        dist_3d = np.linalg.norm(P_pre[:, None] - P_L[None], axis=-1)
        gate_3d = adaptive_gate(speed, trk_par[:, _COL["gate_3d_a_s"]], trk_par[:, _COL["gate_3d_b_m"]])
        a_rows, a_cols = gated_matching(np.where(low[None, :], np.inf, dist_3d), gate_3d, trk_weight)
        a_rows, a_cols = self._young_pass(a_rows, a_cols, P_pre, P_L, trk_par, dt, ~low)
        a_rows, a_cols = _second_pass(a_rows, a_cols, dist_3d, gate_3d, trk_weight, low)
        det_track = np.full(n_det, -1)
        det_track[a_cols] = a_rows

        trk_img = np.full(n_trk, -1)  # image detection matched to each instance
        det_img = np.full(n_det, -1)  # image detection matched to each lidar detection
        lidar_in_image = np.zeros(n_det, bool)
        img_boxes = np.zeros((0, 4))
        if use_image:
            img_boxes = np.asarray(det.image_boxes, float).reshape(-1, 4)
            p_img = box_centres_2d(img_boxes)
            p_pre, pre_ok = self._image_points(np.column_stack([P_pre, self.shape]), project)
            p_L, l_ok = self._image_points(boxes, project)
            l_ok &= ~low  # a low-score detection measures a track in 3D only
            lidar_in_image = l_ok
            # pair p_pre - p_img (px); instances behind the camera cannot match
            cost = np.where(pre_ok[:, None], pixel_distance(p_pre, p_img), np.inf)
            gate = adaptive_gate(
                speed, trk_par[:, _COL["gate_pre_img_a_px_s_per_m"]], trk_par[:, _COL["gate_pre_img_b_px"]]
            )
            b_rows, b_cols = gated_matching(cost, gate, trk_weight)
            trk_img[b_rows] = b_cols
            # pair p_L - p_img (px), gate from the speed of the instance P_L matched, else zero
            det_speed = np.where(det_track >= 0, speed[np.maximum(det_track, 0)] if n_trk else 0.0, 0.0)
            cost = np.where(l_ok[:, None], pixel_distance(p_L, p_img), np.inf)
            gate = adaptive_gate(
                det_speed,
                det_par[:, _COL["gate_lidar_img_a_px_s_per_m"]],
                det_par[:, _COL["gate_lidar_img_b_px"]],
            )
            c_rows, c_cols = gated_matching(cost, gate, det_par[:, _COL["matching"]] > 0)
            det_img[c_rows] = c_cols
            a_rows, a_cols = self._image_links(a_rows, a_cols, trk_img, det_img, trk_par)
            det_track[a_cols] = a_rows

        # conditions 2.1 / 2.2: measured by P_L; image-only support keeps an instance alive
        measured = np.zeros(n_trk, bool)
        measured[a_rows] = True
        supported = measured | (trk_img >= 0)
        self.kf.update(a_rows, P_L[a_cols])
        self.shape[a_rows] = boxes[a_cols, 3:7]
        self.life.vote(a_rows, det.classes[a_cols], det.scores[a_cols])
        if n_trk:  # limits of each instance's class after this frame's votes
            par = self.params(self.life.classes())
            self.life.set_limits(par[:, _COL["min_hits"]], par[:, _COL["max_coast"]])
        self.life.record(measured, supported)
        box2d = np.full((n_trk, 4), np.nan)
        has_img = trk_img >= 0
        box2d[has_img] = img_boxes[trk_img[has_img]]
        # the lidar detection's own image match, when the instance's p_pre found none
        via_det = np.full(n_trk, -1)
        via_det[a_rows] = det_img[a_cols]
        fill = ~has_img & (via_det >= 0)
        box2d[fill] = img_boxes[via_det[fill]]

        # condition 3: delete after max_coast unsupported frames
        alive = self.life.alive()
        self._keep(alive)
        box2d, supported = box2d[alive], supported[alive]

        # condition 1: births
        free = det_track < 0
        if use_image:
            taken_img = np.zeros(len(img_boxes), bool)
            taken_img[trk_img[trk_img >= 0]] = True
            fused = (
                (det_img >= 0) & ~taken_img[np.maximum(det_img, 0)]
                if len(img_boxes)
                else np.zeros(n_det, bool)
            )
            born = free & (fused | ~lidar_in_image)
            # optional, not the paper's rule (off = +inf): a confident lidar detection alone
            born |= free & (det.scores >= det_par[:, _COL["lidar_birth_min_score"]])
        else:
            born = free
        idx = np.flatnonzero(born & ~low)
        self.kf.add(P_L[idx])
        self.shape = np.vstack([self.shape, boxes[idx, 3:7]])
        self.last_box2d = np.vstack([self.last_box2d, np.full((len(idx), 4), np.nan)])
        self.frames_without_box = np.concatenate([self.frames_without_box, np.full(len(idx), NEVER)])
        self.life.add(
            det.classes[idx], det.scores[idx], det_par[idx, _COL["min_hits"]], det_par[idx, _COL["max_coast"]]
        )
        img_report = self._image_tracks(use_image, img_boxes, det, trk_img, det_img, det_track, idx)
        new_box2d = np.full((len(idx), 4), np.nan)
        if use_image and len(idx):
            with_img = det_img[idx] >= 0
            new_box2d[with_img] = img_boxes[det_img[idx][with_img]]
        box2d = np.vstack([box2d, new_box2d])
        supported = np.concatenate([supported, np.ones(len(idx), bool)])

        report = self._report(det.stamp_ns, supported, box2d, project, use_image)
        if img_report is not None:
            report = _concat_reports(report, img_report)
        self.frame_index += 1
        return report

    def _image_links(
        self,
        rows: np.ndarray,
        cols: np.ndarray,
        trk_img: np.ndarray,
        det_img: np.ndarray,
        trk_par: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """3D pairs plus those the image links (not the paper's; the class's ``image_link``).

        A track the 3D pass left unmeasured whose p_pre matched image box j, and a lidar detection
        the 3D pass left free whose p_L matched the same box j, are one object seen in one image
        box: the detection measures the track. Otherwise the detection is born as a new track
        (its depth, or the track's coasted state, is off by more than the 3D gate), takes the
        image box from the track, and the object changes identity.
        """
        linkable = trk_par[:, _COL["image_link"]] > 0 if len(trk_par) else np.zeros(0, bool)
        if not linkable.any():
            return rows, cols
        trk_free = linkable & (trk_img >= 0)
        trk_free[rows] = False
        det_free = det_img >= 0
        det_free[cols] = False
        box_track = np.full(int(max(trk_img.max(initial=-1), det_img.max(initial=-1))) + 1, -1)
        box_track[trk_img[trk_free]] = np.flatnonzero(trk_free)
        d = np.flatnonzero(det_free)
        t = box_track[det_img[d]]
        return np.concatenate([rows, t[t >= 0]]), np.concatenate([cols, d[t >= 0]])

    def _young_pass(
        self,
        rows: np.ndarray,
        cols: np.ndarray,
        P_pre: np.ndarray,
        P_L: np.ndarray,
        trk_par: np.ndarray,
        dt: float,
        first: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Second 3D pass (not the paper's): tracks measured only at birth against the detections left.

        A track born last frame has no velocity yet (zero), so an object moving fast relative
        to the sensor (a parked car passed at 25 m/s when tracking in the sensor frame) falls
        outside the paper's gate and is born again every frame. Its class's
        ``new_track_max_speed_mps`` (unset: no pass) widens that track's 3D gate to
        ``gate_3d_b_m + speed * dt`` for the detections the first pass left, Hungarian on distance.
        Only ``first`` (N,) bool detections take part (low-score ones wait for the second pass).
        """
        v_new = trk_par[:, _COL["new_track_max_speed_mps"]]
        young = (self.life.score_count == 1) & np.isfinite(v_new) if len(trk_par) else np.zeros(0, bool)
        young[rows] = False
        left = first.copy()
        left[cols] = False
        ti, di = np.flatnonzero(young), np.flatnonzero(left)
        if len(ti) == 0 or len(di) == 0:
            return rows, cols
        gate = (trk_par[ti, _COL["gate_3d_b_m"]] + v_new[ti] * dt)[:, None]
        weight = trk_par[ti, _COL["matching"]] > 0
        r2, c2 = gated_matching(np.linalg.norm(P_pre[ti, None] - P_L[None, di], axis=-1), gate, weight)
        return np.concatenate([rows, ti[r2]]), np.concatenate([cols, di[c2]])

    def _image_tracks(
        self,
        use_image: bool,
        img_boxes: np.ndarray,
        det: FrameDetections,
        trk_img: np.ndarray,
        det_img: np.ndarray,
        det_track: np.ndarray,
        born: np.ndarray,
    ) -> TrackReport | None:
        """Image-only tracks (not the paper's, see :mod:`image_tracks`): match, hand over, birth, death.

        ``born`` are the lidar detections just started as instances (the last ``len(born)`` of
        the lifecycle). Returns the image-only tracks to report this frame.
        """
        if self.image_class is None or not use_image:
            return None
        par = self.params(np.array([self.image_class]))[0]
        min_score, min_hits, max_coast = (
            par[_COL["image_birth_min_score"]],
            par[_COL["min_hits"]],
            par[_COL["max_coast"]],
        )
        if not np.isfinite(min_score) and len(self.img) == 0:
            return None
        n_img = len(img_boxes)
        scores = (
            np.asarray(det.image_scores, float).reshape(-1)
            if det.image_scores is not None
            else np.ones(n_img)
        )
        # what the lidar instances and the detections measuring them use is not for image tracks
        claimed = np.zeros(n_img, bool)
        claimed[trk_img[trk_img >= 0]] = True
        claimed[det_img[(det_img >= 0) & (det_track >= 0)]] = True
        free = np.flatnonzero(~claimed)
        self.img.predict()
        rows, cols = self.img.match(img_boxes[free], IMAGE_TRACK_MIN_IOU)
        matched_box = free[cols]
        self.img.update(rows, img_boxes[matched_box], scores[matched_box], min_hits)
        # hand-over: a lidar birth fused with a box an image track matched takes that track's id
        track_of_box = np.full(n_img, -1)
        track_of_box[matched_box] = rows
        first_new = len(self.life) - len(born)
        handed = np.zeros(len(self.img), bool)
        for k, i in enumerate(born.tolist()):
            j = det_img[i]
            if j >= 0 and track_of_box[j] >= 0:
                t = track_of_box[j]
                self.life.ids[first_new + k] = self.img.ids[t]
                self.life.confirmed[first_new + k] |= self.img.confirmed[t]
                handed[t] = True
        reported = np.zeros(len(self.img), bool)
        reported[rows] = True
        show = reported & ~handed & (self.img.confirmed | (self.frame_index < min_hits))
        out = TrackReport(
            det.stamp_ns,
            self.img.ids[show],
            np.full((int(show.sum()), 7), np.nan),  # no 3D box: seen in the image only
            np.full((int(show.sum()), 3), np.nan),
            self.img.score[show],
            np.full(int(show.sum()), self.image_class, np.int64),
            self.img.box[show].copy(),
        )
        self.img.keep(~handed & (self.img.misses < max_coast))
        # births: free boxes no image track matched and no lidar birth used, confident enough
        used = np.zeros(n_img, bool)
        used[matched_box] = True
        used[det_img[born][det_img[born] >= 0]] = True
        new = np.flatnonzero(~claimed & ~used & (scores >= min_score))
        if len(new):
            ids = np.arange(self.life.next_id, self.life.next_id + len(new))
            self.life.next_id += len(new)
            self.img.add(
                img_boxes[new],
                scores[new],
                np.full(len(new), self.image_class),
                ids,
                np.full(len(new), min_hits),
            )
            if self.frame_index < min_hits or min_hits <= 1:  # reported at once, as lidar births are
                out = _concat_reports(
                    out,
                    TrackReport(
                        det.stamp_ns, ids, np.full((len(new), 7), np.nan), np.full((len(new), 3), np.nan),
                        scores[new], np.full(len(new), self.image_class, np.int64), img_boxes[new].copy(),
                    ),
                )  # fmt: skip
        return out

    def _keep(self, mask: np.ndarray) -> None:
        self.kf.keep(mask)
        self.life.keep(mask)
        self.shape = self.shape[mask]
        self.last_box2d = self.last_box2d[mask]
        self.frames_without_box = self.frames_without_box[mask]

    def _boxes_by_iou(self, box2d: np.ndarray, show: np.ndarray, project: Projector) -> np.ndarray:
        """The image boxes the associations gave the instances, re-assigned to the reported ones by IoU.

        The paper's associations compare box centres, so of two cars one behind the other the
        image box of the visible one can go to either. Here a reported instance's affinity to
        each of those boxes is its IoU with the instance's projected 3D box or with its last
        reported image box, whichever is larger; the associations' own pair counts
        ``IMAGE_BOX_KEEP_BONUS`` more and may always match, other pairs need
        ``IMAGE_BOX_MIN_IOU``; Hungarian on the sum. Instances not reported keep theirs out.
        With the class's ``image_box_min_own_iou`` set, a box onto which some instance's
        projected 3D box falls with that IoU or more is forbidden to an instance whose own
        projection overlaps it less: the last-box continuity and the centre-distance
        associations otherwise let a neighbour's track keep an object's box for frames (an
        identity switch when the object's own track takes it back).
        """
        pool = np.unique(box2d[~np.isnan(box2d).any(axis=1)], axis=0)
        out = np.full_like(box2d, np.nan)
        idx = np.flatnonzero(show)
        if len(pool) == 0 or len(idx) == 0:
            return out
        boxes = np.column_stack([self.kf.x[:, :3], self.shape])
        proj_iou = _iou_or_zero(
            projected_box2d(boxes, project, self.cfg.image_width_px, self.cfg.image_height_px), pool
        )
        last = _iou_or_zero(self.last_box2d[idx], pool)
        iou = np.maximum(proj_iou[idx], last)  # a far car's projection is loose, its last image box is tight
        own = (box2d[idx][:, None, :] == pool[None, :, :]).all(axis=-1)  # the associations' pairs
        allowed = own | (iou >= IMAGE_BOX_MIN_IOU)
        par = self.params(self.life.classes()[idx])
        # a box another track's 3D box projects onto is not for a track whose own does not (unset: NaN)
        min_own = par[:, _COL["image_box_min_own_iou"]][:, None]
        allowed &= ~((proj_iou[idx] < min_own) & (proj_iou.max(axis=0)[None, :] >= min_own))
        score = np.where(allowed, iou + IMAGE_BOX_KEEP_BONUS * own, np.nan)
        weight = par[:, _COL["matching"]] > 0
        rows, cols = gated_matching(-score, 0.0, weight)
        out[idx[rows]] = pool[cols]
        return out

    def _occluded(
        self,
        candidate: np.ndarray,
        boxed: np.ndarray,
        box2d: np.ndarray,
        par: np.ndarray,
        project: Projector,
    ) -> np.ndarray:
        """Candidates (confirmed, without an image box this frame) reported through an occlusion.

        A track qualifies while it has been without its image box for at most its class's
        ``report_occluded_frames`` camera frames and its projected 3D box overlaps the image box
        of a ``boxed`` (reported, image-supported) track by ``OCCLUDER_MIN_IOU``: the one behind
        in a crowd, whose box the detector missed or merged. Alone, a track without a box is
        still left out (a false lidar track has no image support to lose).
        """
        out = np.zeros(len(candidate), bool)
        limit = par[:, _COL["report_occluded_frames"]]
        cand = np.flatnonzero(candidate & self.life.confirmed & (self.frames_without_box <= limit))
        if len(cand) == 0 or not boxed.any():
            return out
        boxes = np.column_stack([self.kf.x[cand, :3], self.shape[cand]])
        own = projected_box2d(boxes, project, self.cfg.image_width_px, self.cfg.image_height_px)
        out[cand] = _iou_or_zero(own, box2d[boxed]).max(axis=1) >= OCCLUDER_MIN_IOU
        return out

    def _report(
        self,
        stamp_ns: int,
        supported: np.ndarray,
        box2d: np.ndarray,
        project: Projector | None,
        use_image: bool,
    ) -> TrackReport:
        show = self.life.reportable(supported, self.frame_index)
        if self.cfg.report_coasting:
            show |= self.life.confirmed
        if use_image and self.cfg.image_box_assignment == "iou" and len(self.life):
            box2d = self._boxes_by_iou(box2d, show, project)
        held = show.copy()
        if len(self.life):  # per class, tracks whose detections score too low on average are not reported
            show &= self.life.mean_score() >= self.params(self.life.classes())[:, _COL["report_min_score"]]
        self.held_back = self._track_report(stamp_ns, held & ~show, supported, np.full_like(box2d, np.nan))
        if use_image and len(self.life):  # a camera frame: per class, image-supported tracks only?
            with_image = ~np.isnan(box2d).any(axis=1)
            self.last_box2d[with_image] = box2d[with_image]
            self.frames_without_box = np.where(with_image, 0, self.frames_without_box + 1)
            par = self.params(self.life.classes())
            occluded = self._occluded(show & ~with_image, show & with_image, box2d, par, project)
            show &= with_image | occluded | (par[:, _COL["report_without_image"]] > 0)
        report = self._track_report(stamp_ns, show, supported, box2d)
        if project is not None:
            missing = np.isnan(report.box2d).any(axis=1)
            report.box2d[missing] = projected_box2d(
                report.boxes[missing], project, self.cfg.image_width_px, self.cfg.image_height_px
            )
        return report

    def _track_report(
        self, stamp_ns: int, show: np.ndarray, supported: np.ndarray, box2d: np.ndarray
    ) -> TrackReport:
        """The TrackReport of the instances ``show`` (their image boxes ``box2d[show]``, px)."""
        boxes = np.column_stack([self.kf.x[show, :3], self.shape[show]])
        return TrackReport(
            stamp_ns,
            self.life.ids[show],
            boxes.reshape(-1, 7),
            self.kf.velocity[show],
            self.life.score[show],
            self.life.classes()[show] if len(self.life) else np.zeros(0, np.int64),
            box2d[show].reshape(-1, 4),
            ~supported[show],
        )
