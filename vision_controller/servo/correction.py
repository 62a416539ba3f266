"""Where each camera really is, learnt online from the gripper's markers: a small rigid correction of
its calibrated pose, recursive with forgetting, regularised toward none (``docs/servo.md``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from vision_controller.servo.gripper_pose import project_points, projection_jacobian, rotation, skew

__all__ = [
    "CorrectionConfig",
    "CorrectionUpdate",
    "PoseCorrection",
    "corrected_intrinsics",
    "corrected_projection",
    "lens_projection",
    "split_projection",
    "update_correction",
]


@dataclass(frozen=True)
class CorrectionConfig:
    """How a camera's correction is learnt.

    The correction minimises the images' reprojection errors, each image's weight multiplied by
    ``forgetting`` at every later update (exponential forgetting: a knock's old place fades), plus
    a prior toward no correction that is never forgotten, so a combination the markers cannot
    tell apart (at 5 m a small turn of the camera and a sideways shift look alike) stays where the
    prior puts it. An update whose innovation is beyond ``change_gate`` (chi-square per degree of
    freedom) ``change_after`` times in a row says the camera moved: what the images said is
    dropped and its new place is learnt afresh.
    """

    # Per update (an image): ~50 images remembered. The markers' own errors (their mounts, the
    # detector's bias on a 3 px ball) repeat from image to image at the same pose, so more images
    # would only make a bias look certain; a knock is caught by the change test, not by forgetting.
    forgetting: float = 0.98
    prior_rotation_rad: float = math.radians(1.0)
    # About the optical axis the markers, ~20 px across, see a turn poorly (0.1 px at their ends
    # is 0.5 deg): held close to none.
    prior_roll_rad: float = math.radians(0.1)
    # At 5 m a shift of the camera looks like a turn of it: the turn explains it (a knock mostly
    # turns a camera about its mount), and the shift stays near none.
    prior_translation_m: float = 0.003
    # Along the camera's optical axis (None: ``prior_translation_m``). Uncalibrated, a focal length
    # a percent off looks over the catch region like the camera ~5 cm nearer or farther.
    prior_depth_m: float | None = None
    # Model error on top of the detector's: the markers' mounts and the arm's kinematics (~1 mm at
    # 5 m is ~0.1 px) and the detector's bias (~0.2 px on some markers).
    model_sigma_px: float = 0.5
    # The lens learnt too (None: not; the detections come undistorted): the radial k1 toward
    # ``prior_k1_mean`` with this sigma, and the focal lengths' relative error with
    # ``prior_focal_rel``; with ``prior_k2`` (a sigma; None: not learnt) the radial k2 too, toward
    # ``prior_k2_mean``. With the nominal lens (no distortion) a pose alone cannot image the catch
    # region right (docs/servo.md).
    prior_k1: float | None = None
    prior_k1_mean: float = 0.0
    prior_focal_rel: float = 0.02
    prior_k2: float | None = None
    prior_k2_mean: float = 0.0
    gate_sigmas: float = 5.0  # a marker this far off its prediction is not used
    gate_floor_px: float = 3.0
    change_gate: float = 9.0
    change_after: int = 3
    # A correction is applied to the ball's cameras only where it stands out of its own noise: its
    # chi-square against none (under its covariance) per degree of freedom over this. A good
    # calibration's correction is noise (0.02-0.03 deg at 5 m, millimetres over the catch region,
    # more than a measured calibration's own error); a knock is hundreds of sigmas.
    apply_gate: float = 4.0

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting}")
        for name in (
            "prior_rotation_rad",
            "prior_roll_rad",
            "prior_translation_m",
            "prior_depth_m",
            "prior_k1",
            "prior_focal_rel",
            "prior_k2",
            "model_sigma_px",
            "gate_sigmas",
            "change_gate",
            "apply_gate",
        ):
            value = getattr(self, name)
            if name in ("prior_depth_m", "prior_k1", "prior_k2") and value is None:
                continue
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.prior_k2 is not None and self.prior_k1 is None:
            raise ValueError("prior_k2 needs prior_k1: k2 is learnt only with the rest of the lens")
        if not (math.isfinite(self.prior_k1_mean) and math.isfinite(self.prior_k2_mean)):
            raise ValueError(f"the lens's prior means must be finite, got {self.prior_k1_mean}, {self.prior_k2_mean}")
        if not (isinstance(self.change_after, int) and self.change_after >= 1):
            raise ValueError(f"change_after must be an integer >= 1, got {self.change_after!r}")

    @property
    def learns_lens(self) -> bool:
        return self.prior_k1 is not None

    @property
    def prior_information(self) -> np.ndarray:
        """(6, 6), or (8, 8) when it ``learns_lens``, (9, 9) with k2: the prior's information on
        (rotation vector, translation[, k1, focal_rel[, k2]])."""
        depth_m = self.prior_translation_m if self.prior_depth_m is None else self.prior_depth_m
        lens = [] if self.prior_k1 is None else [self.prior_k1**-2, self.prior_focal_rel**-2]
        if self.prior_k2 is not None:
            lens.append(self.prior_k2**-2)
        return np.diag(
            [self.prior_rotation_rad**-2] * 2
            + [self.prior_roll_rad**-2]
            + [self.prior_translation_m**-2] * 2
            + [depth_m**-2]
            + lens
        )

    @property
    def prior_mean(self) -> np.ndarray:
        """The prior's mean, shaped as ``prior_information``'s side: none but the lens's k1 and k2."""
        mean = np.zeros(len(self.prior_information))
        if self.prior_k1 is not None:
            mean[6] = self.prior_k1_mean
        if self.prior_k2 is not None:
            mean[8] = self.prior_k2_mean
        return mean


@dataclass(frozen=True, eq=False)
class PoseCorrection:
    """One camera's correction: ``xi`` (6,) = (rotation vector, rad; translation, m), in the camera
    frame: the camera's true pose is ``T_camera_world_true = exp(xi) @ T_camera_world``; when the
    lens is learnt too ``xi`` (8,) goes on with its radial ``k1`` and the focal lengths' relative
    error (``K_true`` scales fx, fy by ``1 + focal_rel``), (9,) then its radial ``k2``; ``prior``
    (n, n) the prior's information, ``prior_mean`` (n,) its mean (None: none),
    ``data_information`` (n, n) and ``data_vector`` (n,)
    what the (forgotten) images said, linearised (``xi`` minimises both); ``updates`` how many
    images taught it; ``surprises`` how many updates in a row said the camera moved."""

    xi: np.ndarray
    prior: np.ndarray
    data_information: np.ndarray
    data_vector: np.ndarray
    updates: int = 0
    surprises: int = 0
    prior_mean: np.ndarray | None = None

    @classmethod
    def none(cls, config: CorrectionConfig = CorrectionConfig()) -> PoseCorrection:
        """No correction: the prior alone (with a lens, the prior's lens)."""
        n = len(config.prior_information)
        mean = config.prior_mean
        return cls(mean.copy(), config.prior_information, np.zeros((n, n)), np.zeros(n), prior_mean=mean)

    @property
    def prior_vector(self) -> np.ndarray:
        """(n,): the prior's information times its mean (what the solve adds to the data's vector)."""
        return np.zeros(len(self.xi)) if self.prior_mean is None else self.prior @ self.prior_mean

    @property
    def information(self) -> np.ndarray:
        return self.prior + self.data_information

    @property
    def T(self) -> np.ndarray:
        """(4, 4) ``exp(xi)``: maps the calibrated camera's frame to the true camera's."""
        T = np.eye(4)
        T[:3, :3] = rotation(self.xi[:3])
        T[:3, 3] = self.xi[3:6]
        return T

    @property
    def learns_lens(self) -> bool:
        return len(self.xi) >= 8

    @property
    def k1(self) -> float:
        return float(self.xi[6]) if self.learns_lens else 0.0

    @property
    def focal_rel(self) -> float:
        return float(self.xi[7]) if self.learns_lens else 0.0

    @property
    def k2(self) -> float:
        return float(self.xi[8]) if len(self.xi) == 9 else 0.0

    @property
    def lens(self) -> np.ndarray:
        """(3,): the lens as learnt, (k1, focal_rel, k2) (zeros when it is not learnt)."""
        return np.array([self.k1, self.focal_rel, self.k2])

    @property
    def dist(self) -> np.ndarray:
        """(5,): the learnt lens as OpenCV's plumb bob (k1, k2, 0, 0, 0)."""
        return np.array([self.k1, self.k2, 0.0, 0.0, 0.0])

    @property
    def covariance(self) -> np.ndarray:
        return np.linalg.inv(self.information)

    @property
    def significance(self) -> float:
        """The correction's chi-square against none under its own covariance, per degree of freedom."""
        return float(self.xi @ self.information @ self.xi) / len(self.xi)

    def applied(self, config: CorrectionConfig = CorrectionConfig()) -> PoseCorrection:
        """What the ball's cameras take of it: itself when ``significance`` exceeds the config's
        ``apply_gate``, otherwise none (what it knows kept, so the markers' search is unchanged)."""
        if self.significance > config.apply_gate:
            return self
        return replace(self, xi=np.zeros_like(self.xi))

    @property
    def rotation_deg(self) -> float:
        return math.degrees(float(np.linalg.norm(self.xi[:3])))

    @property
    def translation_m(self) -> float:
        return float(np.linalg.norm(self.xi[3:6]))

    def forgotten(self) -> PoseCorrection:
        """What the images said dropped (the camera moved): the prior alone, from its mean."""
        n = len(self.xi)
        xi = np.zeros(n) if self.prior_mean is None else self.prior_mean.copy()
        return replace(self, xi=xi, data_information=np.zeros((n, n)), data_vector=np.zeros(n), surprises=0)


@dataclass(frozen=True, eq=False)
class CorrectionUpdate:
    """An update's result: the new ``correction``, which markers it ``used`` (N,) bool, and its
    innovation's chi-square per degree of freedom ``nis``, the median over the markers seen (NaN: none)."""

    correction: PoseCorrection
    used: np.ndarray
    nis: float


def split_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``K`` (3, 3) and ``T_camera_world`` (4, 4) of a finite camera ``P`` (3, 4) = K [R | t]."""
    P = np.asarray(P, dtype=float)
    if P.shape != (3, 4) or not np.all(np.isfinite(P)):
        raise ValueError(f"expected a finite (3, 4) projection, got shape {P.shape}")
    K, R, c = cv2.decomposeProjectionMatrix(P)[:3]
    signs = np.diag(np.sign(np.diag(K)))  # RQ leaves the signs free: make K's diagonal positive
    K, R = K @ signs, signs @ R
    if np.linalg.det(R) < 0:  # P given up to a negative scale
        R = -R
        K = -K
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ (c[:3, 0] / c[3, 0])
    return K / K[2, 2], T


def corrected_intrinsics(K: np.ndarray, correction: PoseCorrection) -> np.ndarray:
    """(3, 3): ``K`` with its focal lengths as ``correction`` learnt them (unchanged without a lens)."""
    K = np.array(K, dtype=float)
    if correction.learns_lens:
        K[:2, :2] *= 1.0 + correction.focal_rel
    return K


def corrected_projection(P: np.ndarray, correction: PoseCorrection) -> np.ndarray:
    """(3, 4): the camera ``P`` moved by ``correction``, ``K' exp(xi) [R | t]`` (``K'``: its
    ``corrected_intrinsics``), to the pixels its lens's undistortion gives."""
    K, T_camera_world = split_projection(P)
    return corrected_intrinsics(K, correction) @ (correction.T @ T_camera_world)[:3]


def lens_projection(
    K: np.ndarray, k1: float, focal_rel: float, p_camera: np.ndarray, k2: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points ``p_camera`` (N, 3) to the pixels of a radial lens (``K`` with fx, fy
    scaled by ``1 + focal_rel``, ``x_d = x (1 + k1 r^2 + k2 r^4)``): (N, 2) pixels and their
    (N, 2, 6) derivatives by (the point's x, y, z; k1; focal_rel; k2)."""
    q = np.asarray(p_camera, dtype=float)
    x, y = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
    r2 = x**2 + y**2
    radial = 1.0 + r2 * (k1 + k2 * r2)
    f = np.array([K[0, 0], K[1, 1]]) * (1.0 + focal_rel)
    xd = np.stack([x * radial, y * radial], axis=1)
    uv = xd * f + K[:2, 2]
    # d x_d / d(x, y), then d(x, y) / d q.
    xy = np.stack([x, y], 1)
    D = radial[:, None, None] * np.eye(2) + (2.0 * (k1 + 2.0 * k2 * r2))[:, None, None] * np.einsum(
        "ni,nj->nij", xy, xy
    )
    inv_z = 1.0 / q[:, 2]
    dxy_dq = np.zeros((len(q), 2, 3))
    dxy_dq[:, 0, 0] = dxy_dq[:, 1, 1] = inv_z
    dxy_dq[:, 0, 2], dxy_dq[:, 1, 2] = -x * inv_z, -y * inv_z
    J = np.zeros((len(q), 2, 6))
    J[:, :, :3] = f[None, :, None] * (D @ dxy_dq)
    J[:, :, 3] = f * xy * r2[:, None]
    J[:, :, 4] = np.array([K[0, 0], K[1, 1]]) * xd
    J[:, :, 5] = f * xy * (r2**2)[:, None]
    return uv, J


def update_correction(
    correction: PoseCorrection,
    *,
    K: np.ndarray,
    T_camera_world: np.ndarray,
    p_world: np.ndarray,
    uv: np.ndarray,
    sigma_px: np.ndarray,
    config: CorrectionConfig = CorrectionConfig(),
    change_test: bool = True,
) -> CorrectionUpdate:
    """Learn one camera's correction from one image of the markers.

    Parameters
    ----------
    correction : PoseCorrection
        What was learnt so far.
    K : array-like, shape (3, 3)
        The camera's intrinsics (to undistorted pixels).
    T_camera_world : array-like, shape (4, 4)
        The camera's pose as calibrated, uncorrected (``split_projection`` of its ``P``).
    p_world : array-like, shape (N, 3)
        The markers where the kinematics put them.
    uv : array-like, shape (N, 2)
        Where the camera saw them (undistorted pixels; the image's own when the correction learns
        the lens), NaN rows where it did not.
    sigma_px : array-like, shape (N,)
        Each detection's 1-sigma error, pixels (the model's error is added).
    config : CorrectionConfig
    change_test : bool
        Whether this image may say the camera moved (False: an image of the moving arm, whose
        timing makes its innovation a poor witness; it neither counts nor clears surprises).

    Returns
    -------
    CorrectionUpdate
        Unchanged (but forgetting) when no marker passed the gate.

    Raises
    ------
    ValueError
        If the shapes disagree.
    """
    p_world = np.asarray(p_world, dtype=float)
    uv = np.asarray(uv, dtype=float)
    sigma_px = np.asarray(sigma_px, dtype=float)
    n = len(p_world)
    if p_world.shape != (n, 3) or uv.shape != (n, 2) or sigma_px.shape != (n,):
        raise ValueError(
            f"expected p_world (N, 3), uv (N, 2), sigma_px (N,), got {p_world.shape}, {uv.shape}, {sigma_px.shape}"
        )
    K, T_camera_world = np.asarray(K, dtype=float), np.asarray(T_camera_world, dtype=float)
    lam = config.forgetting
    sigma = np.sqrt(np.where(np.isfinite(sigma_px), sigma_px, np.inf) ** 2 + config.model_sigma_px**2)
    seen = np.all(np.isfinite(uv), axis=1) & np.isfinite(sigma)
    p_camera = p_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    P0 = np.hstack([K, np.zeros((3, 1))])  # projects camera-frame points

    def residual_and_jacobian(xi_at):
        if correction.learns_lens:
            return _lens_residual_and_jacobian(xi_at, K, p_camera, uv)
        R = rotation(xi_at[:3])
        q = p_camera @ R.T + xi_at[3:]
        r = uv - project_points(P0, q)
        J_q = projection_jacobian(P0, q)
        # d q / d(rotation, translation): a small extra rotation turns q - t about the camera.
        J = np.concatenate([-J_q @ skew(q - xi_at[3:]), J_q], axis=2)
        return r, J

    c = replace(
        correction, data_information=lam * correction.data_information, data_vector=lam * correction.data_vector
    )
    if not seen.any():
        return CorrectionUpdate(c, seen, math.nan)
    r, J = residual_and_jacobian(c.xi)
    # The innovation against what is known, over every marker seen: one camera that moved shows
    # all its markers beyond their spread (an outlier, one).
    cov = c.covariance
    nis = _nis(r[seen], J[seen], cov, sigma[seen])
    if change_test:
        c = replace(c, surprises=c.surprises + 1 if np.median(nis) > config.change_gate else 0)
    if c.surprises >= config.change_after:
        c = c.forgotten()
        r, J = residual_and_jacobian(c.xi)
        cov = c.covariance
    # Gate on the prediction's own spread: what the correction's uncertainty and the detection allow.
    spread = np.sqrt(np.einsum("nij,jk,nik->ni", J, cov, J) + sigma[:, None] ** 2)
    with np.errstate(invalid="ignore"):
        used = seen & np.all(np.abs(r) <= np.maximum(config.gate_sigmas * spread, config.gate_floor_px), axis=1)
    if not used.any():
        return CorrectionUpdate(c, used, float(np.median(nis)))
    # This image linearised where the estimate stands: its information and vector join the data's
    # (an extended information filter; the estimate moves by little per image).
    w = 1.0 / sigma[used]
    Jw = (J[used] * w[:, None, None]).reshape(-1, len(c.xi))
    rw = (r[used] * w[:, None]).ravel()
    data_information = c.data_information + Jw.T @ Jw
    data_vector = c.data_vector + Jw.T @ (rw + Jw @ c.xi)
    xi = np.linalg.solve(c.prior + data_information, data_vector + c.prior_vector)
    return CorrectionUpdate(
        replace(c, xi=xi, data_information=data_information, data_vector=data_vector, updates=c.updates + 1),
        used,
        float(np.median(nis)),
    )


def _lens_residual_and_jacobian(
    xi: np.ndarray, K: np.ndarray, p_camera: np.ndarray, uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The markers' residuals (N, 2) in the image's own pixels and their (N, 2, n) derivatives by
    the correction with its lens, at ``xi`` (n,): 8, or 9 with k2."""
    q = p_camera @ rotation(xi[:3]).T + xi[3:6]
    k2 = xi[8] if len(xi) == 9 else 0.0
    uv_model, J_lens = lens_projection(K, xi[6], xi[7], q, k2)
    J_q = J_lens[:, :, :3]
    J = np.concatenate([-J_q @ skew(q - xi[3:6]), J_q, J_lens[:, :, 3 : len(xi) - 3]], axis=2)
    return uv - uv_model, J


def _nis(r: np.ndarray, J: np.ndarray, cov: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """(N,): each residual's (N, 2) chi-square per degree of freedom against its predicted spread."""
    S = np.einsum("nij,jk,nlk->nil", J, cov, J) + np.eye(2) * (sigma**2)[:, None, None]
    return np.einsum("ni,ni->n", r, np.linalg.solve(S, r[..., None])[..., 0]) / 2.0
