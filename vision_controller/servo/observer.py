"""The servo loop's eyes: per camera image, the gripper's markers predicted from the joints and the
corrected camera, found near there, and that camera's correction learnt (``docs/servo.md``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import ArmModel
from vision_controller.cameras.extrinsics import CameraModel, project_px
from vision_controller.cameras.intrinsics import undistort_px
from vision_controller.cameras.rig import CameraCorrection
from vision_controller.perception.markers import MarkerConfig, MarkerDetections, MarkerStatus, detect_markers
from vision_controller.servo.correction import (
    CorrectionConfig,
    PoseCorrection,
    corrected_intrinsics,
    corrected_projection,
    lens_projection,
    split_projection,
    update_correction,
)
from vision_controller.servo.gripper_pose import marker_points, project_points, projection_jacobian, skew
from vision_controller.servo.time_offset import TimeOffsetConfig, TimeOffsetEstimate, TimeOffsetLearner

__all__ = ["GripperMarkerModel", "MarkerObserver", "ServoConfig"]


@dataclass(frozen=True, eq=False)
class GripperMarkerModel:
    """The gripper's markers by their drawing: ``colors_rgb`` (N, 3) 0..255, ``positions_tool_m``
    (N, 3) centres in the arm model's tool frame, ``radius_m`` every marker's radius."""

    colors_rgb: np.ndarray
    positions_tool_m: np.ndarray
    radius_m: float

    def __post_init__(self) -> None:
        colors = np.asarray(self.colors_rgb, dtype=float)
        positions = np.asarray(self.positions_tool_m, dtype=float)
        n = len(positions)
        if n < 3 or colors.shape != (n, 3) or positions.shape != (n, 3):
            raise ValueError(f"expected >= 3 markers, colors_rgb and positions_tool_m (N, 3), got {colors.shape}")
        if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ValueError(f"radius_m must be finite and > 0, got {self.radius_m}")
        object.__setattr__(self, "colors_rgb", colors)
        object.__setattr__(self, "positions_tool_m", positions)


@dataclass(frozen=True)
class ServoConfig:
    """The servo loop's settings: the markers' detector, the corrections' learning, the cameras'
    time offsets' learning (``time_offset``; None: the calibration's), and how much the arm's
    motion between its reported joints and the exposure may cost (``timing_sigma_s``)."""

    markers: MarkerConfig = MarkerConfig()
    correction: CorrectionConfig = CorrectionConfig()
    time_offset: TimeOffsetConfig | None = None
    # With the nominal calibration (no file: the drawing's poses, the datasheet's lens) the cameras
    # are off by their mounting (~0.5 deg, ~1 cm) and their focal lengths (~1.5 %), and their lenses
    # distort: a weak prior, the lens learnt too (``nominal``). The lens's prior is the field's:
    # published calibrations of small industrial lenses (docs/cameras.md) give k1 -0.31..-0.16, so
    # k1 -0.235 +- 0.08 (the markers, where the arm goes, see one camera's k1 poorly: a patch of the
    # image, where k1 looks like focal length and a turn). k2 is not learnt: the markers barely see
    # it, and with the field's k2 (0.095 +- 0.03) the tuning cells caught less (docs/servo.md).
    uncalibrated: CorrectionConfig = CorrectionConfig(
        prior_roll_rad=math.radians(0.5),
        prior_translation_m=0.01,
        prior_depth_m=0.1,
        prior_k1=0.08,
        prior_k1_mean=-0.235,
        prior_focal_rel=0.02,
    )
    timing_sigma_s: float = 0.1
    # Faster than this (any joint) the arm's timing error outweighs a marker image: not searched.
    moving_deg_s: float = 5.0
    window_sigmas: float = 3.0  # the window also holds this many sigmas of the correction's spread
    max_window_px: float = 25.0
    lost_after: int = 3  # frames a camera sees too few markers where predicted before it widens its search
    min_markers: int = 2  # an image with fewer found teaches nothing (a lone blob may be anything)
    # The last frames: the arm still (every joint slower than this) is measured against the ball
    # directly, and a lateral offset of the TCP in between these is commanded away.
    still_deg_s: float = 0.5
    offset_min_m: float = 0.003
    offset_max_m: float = 0.02

    def __post_init__(self) -> None:
        for name in (
            "timing_sigma_s",
            "moving_deg_s",
            "window_sigmas",
            "max_window_px",
            "still_deg_s",
            "offset_min_m",
            "offset_max_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        for name in ("lost_after", "min_markers"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")

    def nominal(self) -> ServoConfig:
        """These settings for the nominal calibration: the weak prior with the lens, and each
        camera's time offset learnt from the moving arm (the nominal calibration has none)."""
        return replace(self, correction=self.uncalibrated, time_offset=self.time_offset or TimeOffsetConfig())


@dataclass
class _CameraState:
    correction: PoseCorrection
    timing: TimeOffsetLearner | None = None  # the camera's time offset, when learnt
    lost: int = 0
    taught_q: np.ndarray | None = None  # the joints of the last image that taught it


@dataclass
class MarkerObserver:
    """Each camera's correction, learnt from every image of it that came with the arm's joints
    (the joints at ``exposure_time_s`` of the image's stamp).

    ``projections``: each camera's calibrated ``P`` (3, 4) to undistorted pixels; ``lenses``: the
    calibration's correction of its detections (none: the image is the pinhole's, or the lens is
    learnt).
    """

    markers: GripperMarkerModel
    arm: ArmModel
    projections: dict[str, np.ndarray]
    lenses: dict[str, CameraCorrection] = field(default_factory=dict)
    config: ServoConfig = ServoConfig()
    last: dict[str, MarkerDetections] = field(default_factory=dict)

    def __post_init__(self) -> None:
        timing = self.config.time_offset
        self._cameras = {
            cam: _CameraState(
                PoseCorrection.none(self.config.correction), None if timing is None else TimeOffsetLearner(timing)
            )
            for cam in self.projections
        }
        self._split = {cam: split_projection(P) for cam, P in self.projections.items()}  # K, T_camera_world
        # By camera: images searched, markers found, images that taught the correction.
        self.counts = {cam: [0, 0, 0] for cam in self.projections}
        # By camera, its last image taken with the arm still: (uv undistorted, sigma_px, q_rad).
        self._still: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def still_view(self, camera_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Camera ``camera_id``'s last image if the arm stood still in it: the markers' undistorted
        pixels (N, 2) (NaN: not found), their sigma_px (N,), and the joints (rad); None otherwise."""
        return self._still.get(camera_id)

    def correction(self, camera_id: str) -> PoseCorrection:
        """Camera ``camera_id``'s correction as learnt (what its markers are searched with)."""
        return self._cameras[camera_id].correction

    def applied(self, camera_id: str) -> PoseCorrection:
        """Camera ``camera_id``'s correction as the ball's rays take it: none while it is within its
        own noise (``CorrectionConfig.apply_gate``), so a good calibration is left as it is."""
        return self.correction(camera_id).applied(self.config.correction)

    def time_offset(self, camera_id: str) -> TimeOffsetEstimate | None:
        """Camera ``camera_id``'s learnt time offset; None when not learnt (yet)."""
        timing = self._cameras[camera_id].timing
        return None if timing is None else timing.estimate()

    def exposure_time_s(self, camera_id: str, t_s: float) -> float:
        """When camera ``camera_id``'s image stamped ``t_s`` was exposed, as known now."""
        timing, lens = self._cameras[camera_id].timing, self.lenses.get(camera_id)
        if timing is not None:
            return float(t_s) - timing.offset_s
        return float(t_s) if lens is None else lens.exposure_time_s(t_s)

    def camera_correction(self, camera_id: str) -> CameraCorrection | None:
        """How camera ``camera_id``'s ball detections are corrected now: the calibration's lens and
        time offset, or what was learnt of them (None: neither, the image taken as it comes)."""
        state, lens = self._cameras[camera_id], self.lenses.get(camera_id)
        if state.timing is None and not state.correction.learns_lens:
            return lens
        K, applied = self._split[camera_id][0], self.applied(camera_id)
        if applied.learns_lens:
            K, dist = corrected_intrinsics(K, applied), applied.dist
        else:
            K, dist = (K, np.zeros(5)) if lens is None else (lens.K, lens.dist)
        offset_s = state.timing.offset_s if state.timing is not None else 0.0 if lens is None else lens.time_offset_s
        return CameraCorrection(K, dist, offset_s)

    def new_throw(self) -> None:
        """A throw starts: what its moving frames say of the time offsets is a segment of its own."""
        for state in self._cameras.values():
            if state.timing is not None:
                state.timing.new_segment()

    def corrected(self, camera_id: str) -> np.ndarray:
        """(3, 4): camera ``camera_id``'s ``P`` as the ball's rays take it (``applied``)."""
        return corrected_projection(self.projections[camera_id], self.applied(camera_id))

    def observe(
        self, camera_id: str, pixels: np.ndarray, *, q_rad: np.ndarray, qd_rad_s: np.ndarray | None
    ) -> MarkerDetections | None:
        """Search camera ``camera_id``'s image ``pixels`` for the markers of the arm at joints
        ``q_rad`` (moving at ``qd_rad_s``, if known) and learn from what it finds; None when the
        arm moves too fast to teach anything, or a marker is behind the camera."""
        cfg = self.config
        state = self._cameras[camera_id]
        self._still.pop(camera_id, None)
        timing = state.timing
        moving = qd_rad_s is not None and np.max(np.abs(qd_rad_s)) > np.deg2rad(cfg.moving_deg_s)
        if moving and timing is None:
            return None
        # A moving arm's image teaches the camera's delay; once that is known well enough, the
        # correction too, from poses all over the catch region (what the lens needs).
        teaches_pose = not moving or timing.sigma_s <= timing.config.teach_sigma_s
        timing_sigma_s = cfg.timing_sigma_s if timing is None else max(timing.sigma_s, timing.config.floor_sigma_s)
        settled = state.correction.surprises == 0 and state.lost == 0
        if settled and state.taught_q is not None and np.allclose(q_rad, state.taught_q, rtol=0.0, atol=1e-5):
            return None  # the pose it just learnt from, unsurprised: the same image again teaches nothing new
        T_world_tool = self.arm.T_world_base @ forward(self.arm.geometry, q_rad)
        p_world = marker_points(T_world_tool, self.markers.positions_tool_m)
        K, T_camera_world = self._split[camera_id]
        T_camera = state.correction.T @ T_camera_world
        depth = p_world @ T_camera[2, :3] + T_camera[2, 3]
        if np.any(depth <= 0.0):
            return None
        uv_ideal = project_points(K @ T_camera[:3], p_world)
        lens = self.lenses.get(camera_id)
        uv_raw = self._image_px(camera_id, T_camera, p_world)
        # The window holds what the correction's uncertainty allows (a knock not yet learnt: wide).
        J = _pose_jacobian(K, p_world, T_camera)
        spread = np.sqrt(np.einsum("nij,jk,nik->n", J, state.correction.covariance[:6, :6], J))  # >= the largest axis
        velocity = None
        if timing is not None and qd_rad_s is not None:  # and the arm's motion over the offset's uncertainty
            velocity = self._velocity_px_s(camera_id, T_camera, q_rad, qd_rad_s)
            spread = np.hypot(spread, np.linalg.norm(velocity, axis=1) * timing_sigma_s)
        margin = np.minimum(cfg.markers.margin_px + cfg.window_sigmas * spread, cfg.max_window_px)
        radius_px = K[0, 0] * self.markers.radius_m / depth
        found = detect_markers(
            pixels,
            uv_predicted=uv_raw,
            colors_rgb=self.markers.colors_rgb,
            radius_px=radius_px,
            margin_px=margin,
            config=cfg.markers,
        )
        self.last[camera_id] = found
        counts = self.counts[camera_id]
        counts[0] += 1
        counts[1] += int(found.found.sum())
        if moving and timing.sigma_s > timing.config.settled_sigma_s:  # the same image teaches the delay
            timing.add(
                uv=found.uv,
                uv_predicted=uv_raw,
                velocity_px_s=velocity,
                sigma_px=found.sigma_px,
                offset_used_s=timing.offset_s,
            )
        if found.found.sum() < cfg.min_markers or not teaches_pose:
            if moving:  # a moving arm's markers may hide or blur: no witness that the camera moved
                return found
            in_image = sum(s is not MarkerStatus.OUTSIDE for s in found.status)
            state.lost = state.lost + 1 if in_image >= cfg.min_markers else 0
            if state.lost >= cfg.lost_after:
                # Too long unseen where expected: the camera moved beyond the search (a knock the
                # change test cannot see); learn afresh, searching as wide as the prior allows.
                state.correction = state.correction.forgotten()
                state.lost = 0
            return found
        if not moving:
            state.lost = 0
        counts[2] += 1
        uv = found.uv.copy()
        if lens is not None and not state.correction.learns_lens:
            uv[found.found] = undistort_px(uv[found.found], lens.K, lens.dist)
        sigma = found.sigma_px.copy()
        if qd_rad_s is not None and timing_sigma_s > 0.0 and np.any(qd_rad_s):
            # The arm's motion over the timing's uncertainty: moving frames count less than still ones.
            dt = 0.01
            later = marker_points(
                self.arm.T_world_base @ forward(self.arm.geometry, q_rad + dt * qd_rad_s), self.markers.positions_tool_m
            )
            speed_px_s = np.linalg.norm(project_points(K @ T_camera[:3], later) - uv_ideal, axis=1) / dt
            sigma = np.hypot(sigma, speed_px_s * timing_sigma_s)
            if np.max(np.abs(qd_rad_s)) < np.deg2rad(cfg.still_deg_s):
                undistorted = uv.copy()
                if state.correction.learns_lens:  # the still view is in the pinhole's pixels
                    ball = self.camera_correction(camera_id)
                    undistorted[found.found] = undistort_px(uv[found.found], ball.K, ball.dist)
                self._still[camera_id] = (undistorted, sigma, np.array(q_rad, dtype=float))
        state.taught_q = np.array(q_rad, dtype=float)
        state.correction = update_correction(
            state.correction,
            K=K,
            T_camera_world=T_camera_world,
            p_world=p_world,
            uv=uv,
            sigma_px=sigma,
            config=cfg.correction,
            change_test=not moving,
        ).correction
        return found

    def _image_px(self, camera_id: str, T_camera_world: np.ndarray, p_world: np.ndarray) -> np.ndarray:
        """(N, 2): the world points in camera ``camera_id``'s image, through its lens as calibrated
        or learnt, the camera at ``T_camera_world``."""
        K = self._split[camera_id][0]
        correction, lens = self._cameras[camera_id].correction, self.lenses.get(camera_id)
        if correction.learns_lens:
            p_camera = p_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
            return lens_projection(K, correction.k1, correction.focal_rel, p_camera, correction.k2)[0]
        if lens is None:
            return project_points(K @ T_camera_world[:3], p_world)
        return project_px(CameraModel(lens.K, lens.dist, np.linalg.inv(T_camera_world)), p_world)

    def _velocity_px_s(self, camera_id: str, T_camera_world: np.ndarray, q_rad: np.ndarray, qd_rad_s: np.ndarray):
        """(N, 2): the markers' image velocity (px/s) in camera ``camera_id`` at ``T_camera_world``."""
        dt = 0.01
        now, later = (
            self._image_px(
                camera_id,
                T_camera_world,
                marker_points(self.arm.T_world_base @ forward(self.arm.geometry, q), self.markers.positions_tool_m),
            )
            for q in (q_rad, q_rad + dt * qd_rad_s)
        )
        return (later - now) / dt


def _pose_jacobian(K: np.ndarray, p_world: np.ndarray, T_camera_world: np.ndarray) -> np.ndarray:
    """(N, 2, 6): d(pixel)/d(correction) at the markers, as ``update_correction`` linearises it."""
    q = p_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    K0 = np.hstack([K, np.zeros((3, 1))])
    J_q = projection_jacobian(K0, q)
    return np.concatenate([-J_q @ skew(q), J_q], axis=2)
