"""Typed configuration models and their YAML form.

The models are the single source of truth: every field carries its default and a
description with its unit, and ``configs/default.yaml`` is rendered from them
(``rugslam config dump``), so the file and the code cannot drift apart. Loading a YAML file
overlays it on the defaults; an unknown key is an error, so a typo never passes silently.

Each stage owns one section (one model below). Add a parameter by adding a field with a
``description`` that names its unit, then regenerate the default file:
``rugslam config dump > configs/default.yaml``.
"""

from __future__ import annotations

import types
import typing
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from rugslam.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def _is_number_type(annotation: Any) -> bool:
    """Whether a field's type is int or float (optionally None): where a YAML true is a mistake."""
    if annotation in (int, float):
        return True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return bool(args) and all(a in (int, float) for a in args)
    return False


class Section(BaseModel):
    """Base of every config model: unknown keys are rejected, values are validated.

    Numbers must be finite (``1e400``, ``.inf`` and ``.nan`` are errors) and a boolean is not
    a number (pydantic would read ``true`` as 1.0). Not pydantic's strict mode: that would
    also refuse YAML ints for floats, ``1e-3`` (a string to YAML 1.1) and lists for tuples.
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_numbers(cls, value: Any, info: ValidationInfo) -> Any:
        field = cls.model_fields.get(info.field_name or "")
        if isinstance(value, bool) and field is not None and _is_number_type(field.annotation):
            raise ValueError("expected a number, not a boolean")
        return value


class IoConfig(Section):
    """Which bag topics feed the pipeline."""

    lidar_topic: str | None = Field(None, description="sensor_msgs/PointCloud2 topic; null = find by type")
    imu_topic: str | None = Field(None, description="sensor_msgs/Imu topic; null = find by type")
    camera_topic: str | None = Field(None, description="sensor_msgs/Image topic; null = find by type")
    camera_info_topic: str | None = Field(
        None, description="sensor_msgs/CameraInfo topic; null = the one beside the image topic"
    )
    max_image_offset_s: float = Field(
        0.05, description="s, largest |image stamp - sweep stamp| for an image to join a frame"
    )
    max_latency_s: float = Field(
        0.2, description="s, longest a message may be recorded after its stamp and still join its frame"
    )
    point_time_scale: float = Field(
        1.0, gt=0, description="unitless, per-point time x this = s (0.001 for a driver writing ms)"
    )
    imu_gyro_scale: float = Field(
        1.0, gt=0, description="unitless, gyro reading x this = rad/s (0.0174533 for deg/s)"
    )
    imu_accel_scale: float = Field(
        1.0, gt=0, description="unitless, accelerometer reading x this = m/s^2 (9.80665 for g)"
    )
    imu_time_offset_s: float = Field(
        0.0, description="s, added to IMU stamps to put them on the lidar's clock"
    )
    check_inputs: bool = Field(
        True, description="refuse inputs whose units look wrong before the run (bool; off to force)"
    )
    prefetch_frames: int = Field(
        2, ge=0, description="sweeps decoded ahead in a second thread (count; 0 = none)"
    )


#: ``prediction.model_dir`` naming the model shipped with the package, not a folder
SHIPPED_PREDICTION_MODEL = "shipped"


class PredictionConfig(Section):
    """Trajectory prediction: MANTRA candidates selected by a Kalman filter, and its training."""

    # The Kalman filter alone is the default: in rugslam map the shipped model's futures are
    # 25-27 % worse at 4 s than the KF's (it learned from exact simulated paths and is fed the
    # tracker's noisy box centres); README, prediction section. Trained on rugslam's own runs of
    # sim03/04/06/07 (tools/train_shipped_prediction.py --from-runs) it is still 4-10 % behind the
    # KF on sim00..sim02 (tools/bench_prediction.py runs), so the KF stays the default.
    model_dir: str | None = Field(
        None,
        description=f"folder of a model from `rugslam predict train`, '{SHIPPED_PREDICTION_MODEL}' (the "
        "package's, trained on sim03..sim07) or null (the Kalman filter alone)",
    )
    past_steps: int = Field(20, ge=2, description="frames of history MANTRA reads (fewer: KF alone)")
    future_steps: int = Field(40, ge=1, description="frames predicted")
    hz: float = Field(10.0, gt=0, description="Hz, track sampling rate the model is trained at")
    num_candidates: int = Field(5, ge=1, description="K, memories read per track = candidate futures")
    candidate_spread: bool = Field(
        True,
        description="best-of-K futures: the selected one, then memories spread by end point over a pool "
        "fitted at training (false: the K most similar memories, the paper's) (bool)",
    )
    selection_rule: Literal["blend", "nearest"] = Field(
        "blend",
        description="how the Kalman rollout picks the future: nearest candidate (the paper) or the blend "
        "fitted on held-out tracks (unitless choice)",
    )
    selection_horizon_s: float = Field(
        1.0, gt=0, description="s, the Kalman rollout the candidates are compared with"
    )
    selection_min_steps: int = Field(
        3, ge=1, description="frames the comparison covers at least (1 s is only 2 frames at 2.5 Hz)"
    )
    validation_fraction: float = Field(
        0.15, ge=0, lt=1, description="share of tracks held out to fit the selection blend (unitless)"
    )
    rotate_to_heading: bool = Field(True, description="normalise each history to heading along +x (bool)")
    kf_accel_std_mps2: float = Field(
        0.5, gt=0, description="m/s^2, Kalman filter white-acceleration noise (refit on training data)"
    )
    kf_meas_std_m: float = Field(0.05, gt=0, description="m, Kalman filter position measurement noise")
    fit_kf_noise: bool = Field(
        True, description="choose kf_accel_std_mps2 on the training windows, stored in the model (bool)"
    )
    lsf_degree: int = Field(2, ge=1, description="degree of the least-squares polynomial baseline (in time)")
    conv_channels: int = Field(16, ge=1, description="channels of the encoders' 1D convolution")
    feature_size: int = Field(48, ge=1, description="size of a past or future feature (encoder GRU state)")
    decoder_max_steps: int = Field(
        12, ge=1, description="GRU steps of the decoder at most; longer futures emit several frames a step"
    )
    residual_to_cv: bool = Field(
        True, description="encode futures relative to the constant-velocity extrapolation (bool)"
    )
    network: Literal["gru", "mlp"] = Field(
        "mlp", description="encoders/decoder: the paper's conv + GRUs, or fully connected (unitless choice)"
    )
    hidden_size: int = Field(256, ge=1, description="width of the mlp network's hidden layers")
    loss: Literal["mse", "displacement"] = Field(
        "displacement", description="stage-1 loss: mean squared error (m^2) or mean displacement (m)"
    )
    alone_loss_weight: float = Field(
        1.0, ge=0, description="weight of the past-alone prediction's loss in stage 1 (unitless; 0 = off)"
    )
    keep_best_epoch: bool = Field(
        True, description="keep stage 1's epoch with the lowest loss on the held-out tracks (bool)"
    )
    future_dropout: float = Field(
        0.3, ge=0, lt=1, description="probability a future feature is zeroed in stage 1 (unitless)"
    )
    batch_size: int = Field(64, ge=1, description="windows per autoencoder training step")
    learning_rate: float = Field(1e-3, gt=0, description="Adam step size of the autoencoder (unitless)")
    stage1_epochs: int = Field(400, ge=1, description="autoencoder epochs (stopped early by the time budget)")
    stage2_epochs: int = Field(3, ge=1, description="memory-controller epochs, memory refilled each epoch")
    write_tolerance_mps: float = Field(
        0.2, gt=0, description="m per s of horizon: a memory misses a step beyond tolerance = this x time"
    )
    mirror_augment: bool = Field(True, description="also train on tracks mirrored about the heading (bool)")
    online_memory: bool = Field(
        False,
        description="in rugslam map, offer each finished track's windows to MANTRA's memory controller, "
        "as the paper's memory learns at test time (bool)",
    )
    max_train_minutes: float = Field(10.0, gt=0, description="min, wall-clock budget of both training stages")


class SlamConfig(Section):
    """The LIO backbone: IMU noise, keyframes, registration, lidar factors, loop closure."""

    # IMU noise, continuous-time densities (a datasheet's values, or an Allan-variance fit)
    imu_acc_noise_density: float = Field(3.99e-3, gt=0, description="m/s^2/sqrt(Hz), accel. white noise")
    imu_gyro_noise_density: float = Field(1.56e-3, gt=0, description="rad/s/sqrt(Hz), gyroscope white noise")
    imu_acc_bias_random_walk: float = Field(
        6.44e-5, gt=0, description="m/s^3/sqrt(Hz), accelerometer bias random walk"
    )
    imu_gyro_bias_random_walk: float = Field(
        3.56e-5, gt=0, description="rad/s^2/sqrt(Hz), gyroscope bias random walk"
    )
    imu_integration_sigma: float = Field(
        1e-4, gt=0, description="m/s/sqrt(Hz), preintegration's own position-integration noise"
    )
    imu_acc_bias_prior_sigma: float = Field(0.1, gt=0, description="m/s^2, first accel. bias prior std")
    imu_gyro_bias_prior_sigma: float = Field(0.01, gt=0, description="rad/s, first gyro bias prior std")
    gravity_m_s2: float = Field(9.80665, gt=0, description="m/s^2, gravity magnitude (along -z of map)")
    # keyframes, as LIO-SAM selects them
    keyframe_distance_m: float = Field(1.0, gt=0, description="m, travel that makes a new keyframe")
    keyframe_angle_rad: float = Field(0.2, gt=0, description="rad, rotation that makes a new keyframe")
    # registration (small_gicp) and the local map
    registration_method: str = Field("gicp", pattern="^(gicp|vgicp)$", description="gicp or vgicp (unitless)")
    registration_voxel_m: float = Field(
        0.25, gt=0, description="m, voxel size the sweep (and the odometry's local map) is downsampled to"
    )
    source_voxel_m: float = Field(
        0.5, gt=0, description="m, voxel size the odometry downsamples each sweep to before registering it"
    )
    source_max_points: int = Field(
        0,
        ge=0,
        description="count, at most this many of those points are registered, an even subset in bag "
        "order (registration's cost follows their count); 0 = all",
    )
    # opt-in, measured on the 40 s test recordings (tools/bench_lio.py --duration 40): VGICP ATE
    # 7.2 / 8.7 / 10.1 mm on sim00 / sim01 / sim02, with 2 context keyframes 7.9 / 8.3 / 10.1
    # (GICP 8.9 / 7.6 / 9.7); rebuilding the GICP target every 2nd keyframe 11.7 / 9.2 mm on sim00 / sim01
    vgicp_context_keyframes: int = Field(
        0,
        ge=0,
        description="count, vgicp: a keyframe's covariances are estimated together with this many "
        "previous keyframes' points (0 = its own sweep alone)",
    )
    target_rebuild_keyframes: int = Field(
        1,
        ge=1,
        description="count, gicp: the registration target is rebuilt from the local map every this "
        "many keyframes (1 = at each; its covariances and k-d tree cost grows with the map)",
    )
    registration_neighbors: int = Field(10, ge=5, description="points per local covariance estimate (count)")
    registration_max_iterations: int = Field(30, ge=1, description="Gauss-Newton iterations at most (count)")
    registration_threads: int = Field(
        1,
        ge=1,
        description="threads of small_gicp's registration and covariances (count; 2 is faster "
        "where a core is idle, slower where none is, and its sums then add in a varying order: "
        "poses differ between runs in their last digits)",
    )
    map_voxel_m: float = Field(0.5, gt=0, description="m, voxel size of the hashed local map")
    map_points_per_voxel: int = Field(20, ge=1, description="points kept per local-map voxel at most (count)")
    map_radius_m: float = Field(
        50.0, gt=0, description="m, local-map voxels farther than this are dropped (LIO-SAM: 50 m)"
    )
    # opt-in: measured, it did not help (a 40-actor crowd, 20 s: ATE 8.4 mm on, 6.5 mm off)
    exclude_movers: bool = Field(
        False, description="leave tracked moving objects' points out of registration and the local map"
    )
    mover_min_speed_mps: float = Field(
        0.3, ge=0, description="m/s, a track this fast is a mover (a still one, e.g. on a trunk, is not)"
    )
    mover_margin_m: float = Field(0.3, ge=0, description="m, a mover's box grows by this on every side")
    max_range_m: float = Field(100.0, gt=0, description="m, sensor range (r_max of the threshold)")
    min_range_m: float = Field(1.0, ge=0, description="m, closer points (the robot itself) are dropped")
    initial_threshold_m: float = Field(2.0, gt=0, description="m, correspondence threshold at start")
    min_motion_m: float = Field(0.1, ge=0, description="m, smaller deviations do not adapt it")
    lidar_min_sigma_m: float = Field(0.01, gt=0, description="m, floor on a lidar factor's translation std")
    lidar_min_sigma_rad: float = Field(0.002, gt=0, description="rad, floor on a lidar factor's rotation std")
    # loop closure
    loop_radius_m: float = Field(10.0, gt=0, description="m, search radius over keyframe positions")
    loop_min_age_s: float = Field(30.0, ge=0, description="s, a loop candidate is this much older")
    loop_min_inlier_fraction: float = Field(
        0.5, gt=0, le=1, description="fraction (0..1) of source points matched for a loop to be accepted"
    )
    loop_huber_k: float = Field(1.345, gt=0, description="Huber threshold of a loop factor (whitened units)")
    # the odometry loop (rugslam.slam.odometry)
    keyframe_max_interval_s: float = Field(
        2.0, gt=0, description="s, a keyframe at least this often, so IMU preintegration stays short"
    )
    registration_min_inlier_fraction: float = Field(
        0.3, ge=0, le=1, description="fraction (0..1) of sweep points matched for a registration to count"
    )
    # registration that cannot silently succeed (rugslam.slam.verification)
    registration_max_threshold_m: float = Field(
        3.0,
        gt=0,
        description="m, ceiling of the adaptive correspondence threshold: a wider one lets every point "
        "match and registration settle in a wrong minimum (large motions are the recovery's job)",
    )
    registration_check_distance_m: float = Field(
        0.5, gt=0, description="m, a registered point is aligned when a map point lies this close"
    )
    registration_min_aligned_fraction: float = Field(
        0.3, ge=0, le=1, description="fraction (0..1) of sweep points aligned for a registration to pass"
    )
    registration_aligned_drop: float = Field(
        0.75,
        ge=0,
        le=1,
        description="unitless, a registration also needs this share of the recent sweeps' median aligned "
        "fraction (sensors and scenes differ in what a good one scores)",
    )
    registration_max_imu_disagreement_rad: float = Field(
        0.05, gt=0, description="rad, largest sweep-to-sweep rotation difference from the IMU's that passes"
    )
    registration_degenerate_ratio: float = Field(
        1e-3,
        gt=0,
        lt=1,
        description="unitless, a registration is degenerate when its weakest translation direction has "
        "less than this share of the strongest one's information (corridors, open fields)",
    )
    recovery: bool = Field(
        True, description="register a failed sweep again from other starting guesses (bool; off to compare)"
    )
    recovery_yaw_step_rad: float = Field(
        0.35, ge=0, description="rad, yaw step of the recovery's extra starting guesses (0 = none)"
    )
    recovery_max_yaw_rad: float = Field(
        1.05, ge=0, description="rad, largest yaw turn the recovery tries either way"
    )
    max_speed_mps: float = Field(
        20.0, gt=0, description="m/s, a faster trajectory is reported as implausible at the end of a run"
    )
    max_turn_rate_rad_s: float = Field(
        4.0, gt=0, description="rad/s, a faster-turning trajectory is reported as implausible"
    )
    initial_rp_sigma_rad: float = Field(0.05, gt=0, description="rad, prior std of the first roll and pitch")
    initial_velocity_sigma_mps: float = Field(0.5, gt=0, description="m/s, prior std of the first velocity")
    imu_max_gap_s: float = Field(
        0.05, gt=0, description="s, longer IMU gaps are bridged (held) with a warning"
    )
    require_imu: bool = Field(
        False, description="refuse a bag without IMU instead of running lidar-only (bool)"
    )
    deskew: bool = Field(True, description="motion-compensate each sweep with the IMU (bool; off to compare)")
    point_timing: Literal["auto", "column", "none"] = Field(
        "auto",
        description="times of sweeps without a per-point time field: from the column angle (right for "
        "a spinning lidar only), none (not deskewed), or auto (column when the sweep covers the full "
        "circle, else none)",
    )
    map_rebuild_m: float = Field(
        0.02, ge=0, description="m, the local map is rebuilt when the graph moves its keyframes this much"
    )
    # LIO-SAM thins its surrounding keyframes by position (surroundingKeyframeDensity, 2 m): a
    # rebuild then costs what the area within map_radius_m holds, not how often it was driven.
    # opt-in: on the first 3000 sweeps of the 10-minute sim05 run, 2.0 / 3 changed neither the
    # speed (rebuilds are a few ms a sweep there) nor the ATE (22.4 against 23.3 mm); sim00_20s
    # is byte-identical either way
    map_rebuild_cell_m: float = Field(
        0.0,
        ge=0,
        description="m, a local-map rebuild takes the newest map_rebuild_per_cell keyframes of each cube "
        "of this edge around the robot (0 = every keyframe within map_radius_m)",
    )
    map_rebuild_per_cell: int = Field(
        3, ge=1, description="count, keyframes per map_rebuild_cell_m cube a rebuild takes at most"
    )
    map_export_voxel_m: float = Field(0.2, gt=0, description="m, voxel size of the exported map.pcd")

    @model_validator(mode="after")
    def _ranges_in_order(self) -> SlamConfig:
        # min >= max would drop every point: the run would have nothing to register
        if self.min_range_m >= self.max_range_m:
            raise ValueError(
                f"min_range_m ({self.min_range_m:g}) must be below max_range_m ({self.max_range_m:g})"
            )
        return self


class ClassTrackingConfig(Section):
    """Tracking parameters of one object class (an entry of ``TrackingConfig.classes``).

    Gates are the paper's theta = a * |v_xy| + b, |v_xy| the track's ground-plane speed (m/s).
    The generic values are reasoned for 10 Hz data without ego-motion compensation: the 3D gate
    covers detector noise (~0.3 m) plus the drift of a far object while the ego vehicle turns
    (~1 m per frame at 30 m); the pixel gates cover the offset between a projected 3D centre
    and a 2D box centre plus that error seen at 10 m.

    The paper's rule is ``lidar_birth_min_score: null``, ``image_birth_min_score: null``,
    ``report_without_image: true``, ``report_min_score: null``, ``min_hits: 3``,
    ``max_coast: 5``, ``matching: paper``, ``new_track_max_speed_mps: null``,
    ``image_box_min_own_iou: null``, ``image_link: false``, ``report_occluded_frames: 0`` (with
    ``TrackingConfig.image_box_assignment: paper``); the generic entry
    keeps it, the KITTI ``car`` / ``pedestrian`` entries depart from it where leave-one-sequence-out
    cross-validation measured better (``tools/bench_tracking.py --cv``, change by change ``--ablation``).
    """

    gate_3d_a_s: float = Field(0.1, ge=0, description="s, 3D gate (P_pre vs P_L) widening per m/s of speed")
    gate_3d_b_m: float = Field(2.0, gt=0, description="m, 3D gate (P_pre vs P_L) at standstill")
    gate_pre_img_a_px_s_per_m: float = Field(
        5.0, ge=0, description="px per m/s, image gate (p_pre vs p_img) widening per m/s of speed"
    )
    gate_pre_img_b_px: float = Field(60.0, gt=0, description="px, image gate (p_pre vs p_img) at standstill")
    gate_lidar_img_a_px_s_per_m: float = Field(
        0.0, ge=0, description="px per m/s, lidar-image gate (p_L vs p_img), speed of the track P_L matched"
    )
    gate_lidar_img_b_px: float = Field(40.0, gt=0, description="px, lidar-image gate (p_L vs p_img)")
    lidar_birth_min_score: float | None = Field(
        None, description="detector score above which lidar alone may start a track; null = the paper's rule"
    )
    min_hits: int = Field(3, ge=1, description="consecutive measured frames confirming a track (count)")
    min_hits_without_camera: int | None = Field(
        None,
        ge=1,
        description="min_hits in lidar-only operation (no camera), where every lidar detection starts a "
        "track; null = min_hits (count)",
    )
    gate_3d_b_m_without_camera: float | None = Field(
        None,
        gt=0,
        description="m, gate_3d_b_m in lidar-only operation (no camera), where every lidar detection "
        "starts a track; null = gate_3d_b_m",
    )
    report_min_score_without_camera: float | None = Field(
        None,
        description="report_min_score in lidar-only operation (no camera), where every lidar detection "
        "starts a track (detector units); null = report_min_score",
    )
    max_coast: int = Field(5, ge=1, description="consecutive unsupported frames that delete a track (death)")
    report_without_image: bool = Field(
        True,
        description="with a camera, also report a track in a frame no image detection supports (its "
        "image box is then its projected 3D box); false reports image-supported frames only (bool)",
    )
    image_birth_min_score: float | None = Field(
        None,
        description="image detector score from which an image detection no lidar instance claims starts "
        "an image-only track (followed in the image, its id handed to the lidar instance born on it); "
        "null = the paper's rule (no image-only tracks)",
    )
    report_min_score: float | None = Field(
        None,
        description="a track is reported only while the mean score of the lidar detections that measured "
        "it is at least this (detector units); null reports all",
    )
    new_track_max_speed_mps: float | None = Field(
        None,
        ge=0,
        description="m/s, speed a track measured only at its birth may have: a second 3D pass matches "
        "such tracks to the detections left within gate_3d_b_m + this x frame time; null = the paper's "
        "(a new track's velocity is zero, its gate gate_3d_b_m)",
    )
    matching: Literal["paper", "max_weight"] = Field(
        "paper",
        description="Hungarian matching of this class's tracks (and, for the lidar-image pair, detections): "
        "paper = as many gated pairs as possible, then the least total distance; max_weight = the largest "
        "total of (gate - distance), so one close pair is not traded for two far ones in a crowd",
    )
    image_box_min_own_iou: float | None = Field(
        None,
        ge=0,
        le=1,
        description="with image_box_assignment iou, an image box that another track's projected 3D box "
        "overlaps by at least this IoU goes to this track only if its own projected 3D box overlaps it as "
        "much; null = any track the associations or its last box tie to it may take it (unitless)",
    )
    image_link: bool = Field(
        False,
        description="a track the 3D pass left unmeasured and a lidar detection it left free that match "
        "the same image box are paired: the detection measures the track (not the paper's: false)",
    )
    report_occluded_frames: int = Field(
        0,
        ge=0,
        description="with report_without_image false, a confirmed track that lost its image box while its "
        "projected 3D box overlaps another reported track's image box (a crowd: the detector missed or "
        "merged the one behind) is still reported, with its projected box, for up to this many camera "
        "frames after its last image box; 0 = image-supported frames only, the paper's (frames)",
    )
    ab3dmot_threshold: float = Field(-0.2, description="AB3DMOT minimum affinity (IoU or GIoU) of a match")
    ab3dmot_min_hits: int = Field(3, ge=1, description="AB3DMOT min_hits (count)")
    ab3dmot_max_age: int = Field(2, ge=1, description="AB3DMOT max_age (frames)")


def _default_class_params() -> dict[str, ClassTrackingConfig]:
    # car / pedestrian: leave-one-sequence-out on the 10 KITTI sequences (tools/bench_tracking.py
    # --cv, TrackEval 2D MOTA + HOTA): gates, car's lidar birth score, the image options, car's
    # matching and hits in earlier grids (all 10 folds; pedestrian 9 of 10); in the current one
    # car: image_box_min_own_iou 0.3, image_link and no young-track pass all 10 folds, 10 coasting
    # frames 9 of 10; pedestrian: the 3D gate 1.5 m 8 of 10 (1.0 before: a pedestrian's lidar
    # centre jumping more than 1 m was born again, an identity switch), 2 hits, image_box_min_own_iou
    # 0.3 and image-supported frames only 9 of 10, the paper's matching and no image_link all 10
    # (10 coasting frames and the mean lidar score 1 all 10 in the grids before). Lidar-only
    # operation, where any detection starts a track and no fold chose, keeps 2 hits (and the
    # pedestrian 1.0 m gate: at 1.5 m its MOTA fell 18.53 -> 9.68, tools/bench_tracking.py). The AB3DMOT
    # values are the ones its paper publishes for KITTI with PointRCNN. person / trolley: chosen on
    # sim03..sim07 (tools/bench_tracking_sim.py). report_occluded_frames: car 2, all 10 folds; for
    # pedestrians it and image_box_min_own_iou are fixed outside the grid at the car folds' values
    # (2 and 0.3, all 10 car folds): they change nothing outside sequence 0017 (the only crowd), so
    # the pedestrian fold that leaves 0017 out has no evidence either way (tools/bench_tracking.py,
    # CV_FIXED).
    sim_class = {
        "gate_3d_b_m": 3.0,
        "gate_lidar_img_b_px": 10.0,
        "min_hits_without_camera": 4,
        "report_min_score_without_camera": 0.8,
        "ab3dmot_threshold": -0.6,
        "ab3dmot_max_age": 4,
    }
    return {
        "default": ClassTrackingConfig(),
        "car": ClassTrackingConfig(
            gate_3d_b_m=3.0,
            lidar_birth_min_score=4.0,
            min_hits=1,
            max_coast=10,
            report_without_image=False,
            image_birth_min_score=0.0,
            matching="max_weight",
            min_hits_without_camera=2,
            image_box_min_own_iou=0.3,
            image_link=True,
            report_occluded_frames=2,
        ),
        "pedestrian": ClassTrackingConfig(
            gate_3d_b_m=1.5,
            gate_3d_b_m_without_camera=1.0,
            min_hits=2,
            min_hits_without_camera=2,
            max_coast=10,
            report_without_image=False,
            report_min_score=1.0,
            image_box_min_own_iou=0.3,
            report_occluded_frames=2,
            ab3dmot_threshold=-0.4,
            ab3dmot_min_hits=1,
            ab3dmot_max_age=4,
        ),
        # the simulator's classes: gates and AB3DMOT's threshold / max_age chosen on sim03..sim07
        # (tools/bench_tracking_sim.py); AB3DMOT's min_hits as published (people 1, vehicles 3).
        # Lidar-only with the sensor detector (rugslam map's default): 4 hits and a mean detector
        # score of 0.8 (lidar-only only: fused operation was not measured), chosen on sim03 and
        # sim04 (tools/tune_tracking_sim.py; the best of both); the simulated detector scores 1.0
        "person": ClassTrackingConfig(**sim_class, ab3dmot_min_hits=1),
        "trolley": ClassTrackingConfig(**sim_class),
    }


class SimDetectorConfig(Section):
    """A detector simulated from the simulator's ground truth, lidar and image separately (seeded).

    An object with n lidar points is missed with probability
    1 - (1 - lidar_miss_rate) * (1 - exp(-n / lidar_miss_points)), never detected when n = 0;
    an object the image does not show has no image detection. Zero everywhere = the truth.
    """

    seed: int = Field(0, ge=0, description="random seed of misses, false positives and noise")
    lidar_miss_rate: float = Field(
        0.05, ge=0, le=1, description="unitless, chance a well-seen object has no lidar detection"
    )
    lidar_miss_points: float = Field(
        10.0, ge=0, description="points, scale of the extra miss chance exp(-points / this) (0 = none)"
    )
    lidar_false_positives: float = Field(
        0.3, ge=0, description="per frame, mean (Poisson) number of false lidar boxes"
    )
    lidar_false_positive_range_m: float = Field(
        30.0, gt=0, description="m, false lidar boxes lie uniformly within this ground range"
    )
    lidar_position_std_m: float = Field(0.1, ge=0, description="m, std of the box centre noise per axis")
    lidar_yaw_std_rad: float = Field(0.1, ge=0, description="rad, std of the box heading noise")
    lidar_class_confusion: float = Field(
        0.05, ge=0, le=1, description="unitless, chance a lidar box carries another dynamic class"
    )
    image_miss_rate: float = Field(
        0.1, ge=0, le=1, description="unitless, chance a visible object has no image detection"
    )
    image_false_positives: float = Field(
        0.3, ge=0, description="per frame, mean (Poisson) number of false image boxes"
    )
    image_box_std_px: float = Field(3.0, ge=0, description="px, std of the noise on each image box edge")
    image_class_confusion: float = Field(
        0.05, ge=0, le=1, description="unitless, chance an image box carries another dynamic class"
    )


class LandmarkConfig(Section):
    """Confirmed tracks as dynamic landmarks in a fixed-lag smoother (rugslam.objects.landmarks)."""

    enabled: bool = Field(True, description="smooth the confirmed tracks' states in rugslam map (bool)")
    lag_s: float = Field(1.0, gt=0, description="s, how long object states stay in the smoother")
    accel_psd_m2ps3: float = Field(1.0, gt=0, description="m^2/s^3, motion factor acceleration density")
    measurement_sigma_m: float = Field(0.15, gt=0, description="m, std. dev. of a detection centre")
    velocity_prior_sigma_mps: float = Field(2.0, gt=0, description="m/s, prior on a new track's velocity")
    association_gate_m: float = Field(2.0, gt=0, description="m, a measured track takes a detection so near")


class TrackingConfig(Section):
    """3D multi-object tracking: the paper's lidar-camera fusion tracker and the AB3DMOT baseline.

    Gates, birth rule and lifecycle are per class (``classes``): a track uses the entry of its
    voted class, a detection that of its class, anything else the ``default`` entry.
    """

    frame_period_s: float = Field(0.1, gt=0, description="s, time between frames when detections carry none")
    classes: dict[str, ClassTrackingConfig] = Field(
        default_factory=_default_class_params,
        description="per-class gates, birth rule and lifecycle by lower-case class name, plus 'default'; "
        "car and pedestrian from leave-one-sequence-out on KITTI, "
        "person and trolley chosen on sim03..sim07",
    )
    init_pos_var_m2: float = Field(1.0, gt=0, description="m^2, initial position variance of a new track")
    init_vel_var_m2ps2: float = Field(100.0, gt=0, description="(m/s)^2, initial velocity variance")
    process_pos_var_m2ps: float = Field(0.1, gt=0, description="m^2 per s, position process noise")
    process_vel_var_m2ps3: float = Field(4.0, gt=0, description="(m/s)^2 per s, velocity process noise")
    meas_var_m2: float = Field(0.1, gt=0, description="m^2, variance of a lidar box centre")
    second_pass_min_score: float | None = Field(
        None,
        ge=0,
        le=1,
        description="unitless (0..1), in rugslam map: person / trolley detections from this score up to "
        "the detector's operating score also go to the tracker, as low-score detections that only "
        "measure the tracks the first 3D pass left unmatched and never start one (ByteTrack's second "
        "association); null = the operating score alone",
    )
    report_coasting: bool = Field(
        False, description="track files list unsupported confirmed tracks too (bool; rugslam map always does)"
    )
    image_box_assignment: Literal["paper", "iou"] = Field(
        "iou",
        description="image box reported for a fused track: the one the paper's centre-distance "
        "associations matched (paper), or those boxes re-assigned to the reported tracks by IoU with "
        "their projected 3D boxes (iou)",
    )
    image_width_px: int = Field(1242, gt=0, description="px, image width for clipping projected boxes")
    image_height_px: int = Field(375, gt=0, description="px, image height for clipping projected boxes")
    ab3dmot_metric: str = Field("giou_3d", pattern="^(giou_3d|iou_3d)$", description="AB3DMOT affinity")
    sim_detector: SimDetectorConfig = Field(
        default_factory=SimDetectorConfig, description="simulated detections from sim ground truth"
    )
    landmarks: LandmarkConfig = Field(
        default_factory=LandmarkConfig, description="confirmed tracks as landmarks in a fixed-lag smoother"
    )

    @field_validator("classes", mode="before")
    @classmethod
    def _overlay_class_defaults(cls, value: Any) -> Any:
        """Given entries overlay the default ones key by key (a YAML naming only car keeps the rest)."""
        if not isinstance(value, dict):
            return value  # validation reports it
        merged: dict[str, Any] = {k: v.model_dump() for k, v in _default_class_params().items()}
        for name, entry in value.items():
            key = str(name).lower()
            entry = entry.model_dump() if isinstance(entry, BaseModel) else entry
            merged[key] = {**merged.get(key, {}), **entry} if isinstance(entry, dict) else entry
        return merged

    def for_class(self, name: str) -> ClassTrackingConfig:
        """The entry of a class name (case-insensitive), else the 'default' entry."""
        entry = self.classes.get(name.lower()) or self.classes.get("default")
        return entry if entry is not None else ClassTrackingConfig()


class SceneContextConfig(Section):
    """The scene's memory as a detection cue (rugslam.objects.detection.context; needs poses).

    On by default in `rugslam map`: on the test scenarios (tools/bench_detection.py --context) it
    cut false positives by 22-30 % and raised person AP, and the whole run's paper MOTA rose.

    Range images of past sweeps in ``map`` say per cluster whether its space was occupied long
    before (static evidence: person / trolley candidates become clutter) or seen free (motion
    evidence: clutter of an object's size becomes class ``other``).
    """

    enabled: bool = Field(
        True, description="use the past sweeps' evidence (rugslam map; off: each sweep alone)"
    )
    report_other: bool = Field(
        True, description="clutter with motion evidence comes out as class 'other' (off: static rule only)"
    )
    history_s: float = Field(6.0, gt=0, description="s, how far back past sweeps are held")
    interval_s: float = Field(0.5, gt=0, description="s, one past sweep is held per this interval")
    resolution_deg: float = Field(1.0, gt=0, description="deg, pixel of the past sweeps' range images")
    max_points: int = Field(32, ge=1, description="points of each cluster tested (count, evenly spread)")
    free_margin_m: float = Field(
        0.3, ge=0, description="m, a past ray must pass a point by this to see it free"
    )
    free_margin_per_m: float = Field(0.01, ge=0, description="m per m of range, added to free_margin_m")
    occupied_margin_m: float = Field(
        0.3, ge=0, description="m, a past return up to this much nearer than a point (not farther): occupied"
    )
    static_min_age_s: float = Field(
        5.0, ge=0, description="s, static evidence needs a sweep this old that saw the place occupied "
        "(longer than an actor's stop: the simulator's stop 1-4 s)"
    )
    static_min_occupied_share: float = Field(
        0.5, ge=0, le=1, description="unitless, share of a cluster's points that old sweep saw occupied"
    )
    static_max_free_share: float = Field(
        0.1, ge=0, le=1, description="unitless, static evidence: no past sweep saw more of the cluster free"
    )
    motion_min_age_s: float = Field(0.4, ge=0, description="s, motion evidence from sweeps at least this old")
    motion_max_age_s: float = Field(3.0, ge=0, description="s, motion evidence from sweeps at most this old")
    motion_min_share: float = Field(
        0.5, ge=0, le=1, description="unitless, motion evidence: share of a cluster one past sweep saw free"
    )
    motion_min_sweeps: int = Field(
        3, ge=1, description="past sweeps (count) in that age window that must each show motion evidence"
    )
    motion_veto_age_s: float = Field(
        1.0, ge=0, description="s, no motion evidence where a sweep this old saw the place occupied"
    )
    motion_veto_share: float = Field(
        0.1, ge=0, le=1, description="unitless, share of the cluster that sweep saw occupied (the veto)"
    )
    other_max_length_m: float = Field(
        6.0, gt=0, description="m, longest box side of a moving unknown cluster reported as 'other'"
    )
    track_moved_m: float = Field(
        1.0, ge=0, description="m, a confirmed track that moved this far exempts its clusters (static rule)"
    )
    track_exempt_m: float = Field(
        1.0, ge=0, description="m, clusters this close to such a track's predicted centre are exempt"
    )


class DetectionConfig(Section):
    """Lidar object detection (rugslam.objects.detection.lidar): ground, clusters, a learned classifier.

    Points are in the lidar frame (z roughly up). The ground is a local lower surface on an xy
    grid; what stands above it is clustered on a voxel grid, boxed and classified.
    """

    process: bool = Field(
        True,
        description="rugslam map clusters each sweep in a process of its own while the main process "
        "registers it (both cores used; the same detections; not on a 1-core machine); false: in the "
        "main process",
    )
    ground_method: Literal["local", "patchwork"] = Field(
        "local", description="ground segmentation: local lower surface (ours) or Patchwork++ (extra 'ground')"
    )
    ground_cell_m: float = Field(0.5, gt=0, description="m, xy cell of the ground grid")
    ground_range_m: float = Field(
        45.0, gt=0, description="m, half side of the ground grid around the sensor (farther: not ground)"
    )
    ground_max_slope_deg: float = Field(
        40.0,
        gt=0,
        lt=90,
        description="deg, steepest rise the ground surface may follow from cell to cell (larger also "
        "follows bushes and trunks up; 40 balances the two on sim02, the most rugged scenario)",
    )
    ground_height_m: float = Field(
        0.15, gt=0, description="m, points this close to the local ground surface are ground"
    )
    ground_slope_seeds: bool = Field(
        False,
        description="a cell's ground plane is fitted only to points the slope bound allows from the lowest "
        "point of their 0.1 m sub-cell (an object's points right above its foot do not lift the plane); "
        "opt-in: tools/configs/ground_fill.yaml",
    )
    ground_fill_m: float = Field(
        0.0,
        ge=0,
        description="m, half width of the window from which a cell holding an object borrows the ground "
        "plane of its ground-looking neighbours (0 = off; opt-in 1.5: tools/configs/ground_fill.yaml)",
    )
    ground_fill_rise_m: float = Field(
        0.2,
        gt=0,
        description="m, a cell's own surface this far above its neighbours' plane is replaced by it",
    )
    patchwork_sensor_height_m: float = Field(
        1.05, gt=0, description="m, lidar height above the ground (Patchwork++ only)"
    )
    range_m: float = Field(40.0, gt=0, description="m, horizontal range within which objects are detected")
    min_height_m: float = Field(
        0.1, ge=0, description="m, points lower above the ground surface are not clustered"
    )
    max_height_m: float = Field(
        2.5, gt=0, description="m, points higher above the ground surface (canopies) are not clustered"
    )
    voxel_m: float = Field(0.2, gt=0, description="m, voxel edge of the clustering grid")
    min_points: int = Field(5, ge=1, description="points a cluster needs to be considered (count)")
    max_footprint_m: float = Field(
        4.0, gt=0, description="m, clusters with a longer box side are static clutter without classifying"
    )
    merge_splits: bool = Field(
        False,
        description="rejoin pairs of clusters (a trolley's basket and handle, a far person cut between "
        "beams) whose union the classifier calls an actor more surely than either part",
    )
    merge_max_distance_m: float = Field(
        1.2, gt=0, description="m, greatest bird's-eye distance of two box centres for a merge"
    )
    merge_max_size_m: tuple[float, float, float] = Field(
        (1.5, 1.0, 2.1), description="m, largest length, width, height of a merged cluster's box"
    )
    classifier: Literal["mlp", "pointnet"] = Field(
        "mlp",
        description="shipped cluster classifier: an MLP on 29 geometric features, or a PointNet-style "
        "network that also sees each cluster's points (trained with the crowd variants)",
    )
    weights: str | None = Field(
        None, description="cluster classifier weights (.pt beside its .json); null = the shipped `classifier`"
    )
    complete_height: bool = Field(
        True,
        description="a person / trolley box lower than its class's height grows to it: down from its "
        "top (its lower part hidden), or up from its floor where its top is at the lidar's highest beam",
    )
    min_score: float | None = Field(
        None,
        ge=0,
        le=1,
        description="unitless (0..1), least classifier probability of a reported detection; null = the "
        "weights' own (their JSON's min_score, chosen on a held-out training scenario; 0.5 if none)",
    )
    other_min_points: int = Field(
        10, ge=1, description="points an unknown moving cluster needs to be reported as 'other' (count)"
    )
    context: SceneContextConfig = Field(
        default_factory=SceneContextConfig,
        description="past sweeps' evidence per cluster: static (not an actor) or moved (class 'other')",
    )


class CameraDetectionConfig(Section):
    """Camera object detection (rugslam.objects.detection.camera): image boxes for the fusion tracker.

    ``detector`` picks rugslam's own CenterNet-style network trained on the simulator (shipped),
    a user's YOLO-style ONNX model run through OpenCV's dnn module, or none (lidar-only tracking,
    the default).
    """

    detector: Literal["shipped", "onnx", "none"] = Field(
        "none",
        description="image detector: shipped (rugslam's, trained on the simulator), a YOLO-style ONNX "
        "model (onnx_model), or none (lidar-only)",
    )
    shipped_weights: str | None = Field(
        None, description="weights file of the shipped detector (detector: shipped; default: the package's)"
    )
    shipped_threads: int = Field(
        1, ge=1, description="torch threads of the shipped detector's forward pass (count; on a busy "
        "2-core machine a second thread costs more CPU than it saves)",
    )
    onnx_model: str | None = Field(None, description="path of the ONNX model file (detector: onnx)")
    onnx_format: Literal["yolov5", "yolov8"] = Field(
        "yolov5",
        description="ONNX output layout: yolov5 (1, N, 5 + C) with objectness, yolov8 (1, 4 + C, N) without",
    )
    input_width_px: int = Field(640, gt=0, description="px, network input width (ONNX; letterboxed)")
    input_height_px: int = Field(640, gt=0, description="px, network input height (ONNX; letterboxed)")
    class_map: dict[int, Literal["person", "trolley", "other"]] = Field(
        default_factory=lambda: {0: "person", 1: "other", 2: "other", 3: "other", 5: "other", 7: "other",
                                 16: "other"},  # fmt: skip
        description="ONNX class index -> person / trolley / other; unlisted classes are dropped "
        "(default: COCO person, and bicycle, car, motorcycle, bus, truck, dog as other)",
    )
    min_score: float = Field(
        0.3, ge=0, le=1, description="unitless (0..1), least score of a reported image detection"
    )
    nms_iou: float = Field(
        0.5, gt=0, le=1, description="unitless, IoU above which the lower-scored of two boxes is suppressed"
    )


class MappingConfig(Section):
    """Clean static map: removal by tracks and by residual + free space, the delay buffer."""

    clean: bool = Field(
        True, description="remove dynamic points from static_map.pcd (bool; false = raw only)"
    )
    delay_sweeps: int = Field(
        20,
        ge=0,
        description="sweeps held before commit, so late-confirmed and found-again tracks still clean them "
        "(count; 20 = 2 s at 10 Hz)",
    )
    process: bool = Field(
        False,
        description="run the mapper in a process of its own beside the next sweeps (bool; same "
        "outputs; on this project's 2-core machine 3-5 % slower than the thread: a sweep's 5 MB "
        "cross a pipe; not on a 1-core machine)",
    )
    thread: bool = Field(
        True,
        description="run the mapper in a worker thread beside the next sweeps (bool; same outputs, "
        "labels streamed up to 3 sweeps later; +19 % sweeps/s on 2 cores)",
    )
    box_margin_m: float = Field(0.3, ge=0, description="m, a track's box grown by this sideways and on top")
    floor_margin_m: float = Field(
        0.5,
        ge=0,
        description="m, and by this below (the box height is noisy; feet and wheels touch the ground)",
    )
    position_std_k: float = Field(
        2.0, ge=0, description="boxes also grown by this many track position stds, where given (unitless)"
    )
    backward_horizon_s: float = Field(
        0.5, ge=0, description="s, a new track's box extrapolated back over its tentative frames"
    )
    forward_horizon_s: float = Field(
        1.0, ge=0, description="s, after its last report a track's predicted box keeps removing"
    )
    extrapolation_growth_mps: float = Field(
        0.5, ge=0, description="m/s, box growth per second of extrapolation (prediction error)"
    )
    remove_stationary: bool = Field(
        True, description="remove tracks that never moved too, e.g. a parked trolley (bool)"
    )
    stationary_travel_m: float = Field(
        0.5, ge=0, description="m, a track that never left this radius counts as stationary"
    )
    mover_backward_horizon_s: float | None = Field(
        2.0,
        ge=0,
        description="s, backward_horizon_s for a mover (left stationary_travel_m, or mover_min_speed_mps); "
        "null = the same",
    )
    mover_forward_horizon_s: float | None = Field(
        2.0,
        ge=0,
        description="s, forward_horizon_s for a mover (left stationary_travel_m, or mover_min_speed_mps); "
        "null = the same",
    )
    mover_min_speed_mps: float = Field(
        0.3, ge=0, description="m/s, a track whose reported speeds' median reaches this is a mover too"
    )
    delete_on_birth: bool = Field(
        True, description="on a track's first report, delete committed map voxels inside its box (bool)"
    )
    bridge_max_gap_s: float = Field(
        4.0,
        ge=0,
        description="s, a new track continuing a track lost at most this long before is bridged: its box "
        "interpolated over the gap's sweeps still held (0 = off)",
    )
    bridge_gate_m: float = Field(
        1.0, ge=0, description="m, the lost track's predicted centre must lie this close to the new one's"
    )
    bridge_gate_mps: float = Field(1.0, ge=0, description="m per s of gap, added to bridge_gate_m")
    clean_unreported_tracks: bool = Field(
        True,
        description="the map also removes the points of confirmed tracks that tracks.csv leaves out for "
        "their mean detector score alone (tracking's report_min_score): the tracker wants only sure "
        "tracks, the map every object's points out",
    )
    detection_min_score: float | None = Field(
        None,
        ge=0,
        le=1,
        description="unitless (0..1), also remove the points inside every person / trolley / other "
        "detection box of the sweep scoring at least this (grown by box_margin_m, floor_margin_m "
        "below), though below detection.min_score the tracker never sees it; null = off (tracks only)",
    )
    residual: bool = Field(
        True, description="also remove by residual + free space, for what tracks miss (bool)"
    )
    established_sweeps: int = Field(
        3, ge=1, description="sweeps a map voxel needs before it explains new points (count)"
    )
    surface_cell_m: float = Field(0.5, gt=0, description="m, cell of the static surface's local planes")
    surface_min_samples: int = Field(4, ge=3, description="map voxels a cell needs to have a plane (count)")
    residual_sigma_m: float = Field(0.05, gt=0, description="m, range noise std added to the plane's spread")
    residual_threshold: float = Field(
        3.0, gt=0, description="s = r_plane / sqrt(||P||) above this makes a point a candidate (unitless)"
    )
    free_history_sweeps: int = Field(
        10, ge=0, description="past sweeps whose rays test a candidate for free space (count)"
    )
    free_future_sweeps: int | None = Field(
        5,
        ge=0,
        description="later sweeps (of the delay_sweeps held) whose rays also test a candidate (count; "
        "null = all held)",
    )
    range_image_resolution_deg: float = Field(1.0, gt=0, description="deg, pixel of the range images")
    free_margin_m: float = Field(0.3, ge=0, description="m, a ray must pass a point by this to see it free")
    free_margin_per_m: float = Field(0.01, ge=0, description="m per m of range, added to free_margin_m")
    min_free_sweeps: int = Field(
        2, ge=1, description="sweeps that must see a candidate free to remove it (count)"
    )
    occupied_veto_s: float = Field(
        0.45,
        ge=0,
        description="s, a candidate stays when a sweep this far in time saw a return at it in its own pixel "
        "(thin or edge structure other rays missed; 0 = off)",
    )


class Config(Section):
    """Everything `rugslam map` and the library stages read."""

    io: IoConfig = Field(default_factory=IoConfig, description="bag topics and frame assembly")
    tracking: TrackingConfig = Field(default_factory=TrackingConfig, description="3D multi-object tracking")
    slam: SlamConfig = Field(default_factory=SlamConfig, description="LIO backbone: IMU, registration, graph")
    prediction: PredictionConfig = Field(
        default_factory=PredictionConfig, description="trajectory prediction (MANTRA + Kalman filter)"
    )
    detection: DetectionConfig = Field(
        default_factory=DetectionConfig, description="lidar object detection: ground, clusters, classifier"
    )
    camera: CameraDetectionConfig = Field(
        default_factory=CameraDetectionConfig, description="camera object detection: image boxes for fusion"
    )
    mapping: MappingConfig = Field(
        default_factory=MappingConfig, description="clean static map: dynamic-point removal, delay buffer"
    )


# ---------------------------------------------------------------------------------------
# YAML <-> models


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, but a key given twice in one mapping is an error (not "last wins")."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)  # type: ignore[no-untyped-call]
            if isinstance(key, typing.Hashable) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def default(model: type[BaseModel], name: str) -> Any:
    """The default of field ``name`` of a config model: for code whose own defaults must be the
    models' (the models are the single source of truth)."""
    return model.model_fields[name].get_default(call_default_factory=True)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, turning I/O and syntax problems (and repeated keys) into a ConfigError."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=_UniqueKeyLoader)
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text (UTF-8) file") from exc
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    except yaml.constructor.ConstructorError as exc:
        line = f" at line {exc.problem_mark.line + 1}" if exc.problem_mark else ""
        raise ConfigError(f"{path}: {exc.problem}{line}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc.__class__.__name__})") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def validate(model: type[BaseModel], data: dict[str, Any], source: str = "config") -> BaseModel:
    """Build ``model`` from ``data``; the first validation problem becomes one line."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = "".join(f"{p}: " if i == len(err["loc"]) - 1 else f"{p}." for i, p in enumerate(err["loc"]))
        given = err.get("input")
        shown = f" (got {given!r})" if isinstance(given, int | float | str) and len(repr(given)) < 40 else ""
        msg = err["msg"].removeprefix("Value error, ")  # a model check's message names its fields
        raise ConfigError(f"{source}: {where}{msg}{shown}") from exc


def load_config(path: str | Path | None = None) -> Config:
    """The effective config: defaults, overlaid with the YAML file at ``path`` if given."""
    if path is None:
        return Config()
    return validate(Config, load_yaml(path), str(path))  # type: ignore[return-value]


def _scalar(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, width=1000).strip()
    return text.removesuffix("\n...").removesuffix("...").strip()


def _render(model: BaseModel, indent: int, lines: list[str]) -> None:
    pad = "  " * indent
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        if info.description:
            lines.append(f"{pad}# {info.description}")
        if isinstance(value, BaseModel):
            lines.append(f"{pad}{name}:")
            _render(value, indent + 1, lines)
        elif isinstance(value, dict) and value and all(isinstance(v, BaseModel) for v in value.values()):
            lines.append(f"{pad}{name}:")  # a mapping of sections: each entry rendered as one
            for key, entry in value.items():
                lines.append(f"{pad}  {key}:")
                _render(entry, indent + 2, lines)
        else:
            dumped = value.model_dump() if isinstance(value, BaseModel) else value
            lines.append(f"{pad}{name}: {_scalar(dumped)}")


def to_yaml(model: BaseModel, header: str | None = None) -> str:
    """YAML text of a model, each field preceded by its description as a comment."""
    lines: list[str] = []
    if header:
        lines.extend(f"# {line}" if line else "#" for line in header.splitlines())
    _render(model, 0, lines)
    return "\n".join(lines) + "\n"


DEFAULT_HEADER = """rugslam configuration: every parameter with its default and unit.
Generated by `rugslam config dump`; copy it, change what you need, pass it with --config.
Keys you leave out keep these defaults; unknown keys are an error."""


def write_config(model: BaseModel, path: str | Path) -> None:
    """Write the effective config next to an output, atomically."""
    from rugslam.io.files import atomic_write_text

    atomic_write_text(path, to_yaml(model, DEFAULT_HEADER))
