"""When each camera's images were really exposed, learnt online from the gripper's markers while the
arm moves: the camera's time offset (a frame stamped ``t`` was exposed at ``t - offset``) by least
squares over the moving frames (``docs/servo.md``, "With the nominal calibration")."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TimeOffsetConfig", "TimeOffsetEstimate", "TimeOffsetLearner"]


@dataclass(frozen=True)
class TimeOffsetConfig:
    """How a camera's time offset is learnt from moving frames.

    A moving marker is seen where the arm was at the exposure: against the kinematics of the
    reported joints at ``stamp - offset`` it is off by its image velocity times the offset's error.
    What else is off in a moving frame (the pose or the lens not yet learnt) changes little over
    one throw's motion: a bias per throw and camera takes it, so the offset is what the markers'
    changing speed explains.
    """

    prior_s: float = 0.0  # the nominal calibration says none
    # Weak: the cameras' delays are tens of ms (docs/cameras.md draws 20-60 ms).
    prior_sigma_s: float = 0.05
    model_sigma_px: float = 0.5  # on top of the detector's: the kinematics, the bias's own drift
    min_speed_px_s: float = 20.0  # a frame whose markers move slower teaches little: not used
    min_frames: int = 6  # moving frames before an estimate is given
    gate_px: float = 4.0  # a marker this far off the frame's prediction (the bias removed) is not used
    # Known this well, the moving arm's images are not searched any more (they cost, and teach little).
    settled_sigma_s: float = 0.001
    # Known this well, the moving arm's images teach the camera's pose and lens too.
    teach_sigma_s: float = 0.003
    # A moving frame's timing error once settled: the joints' interpolation between reports, the
    # offset's own error.
    floor_sigma_s: float = 0.002

    def __post_init__(self) -> None:
        for name in (
            "prior_sigma_s",
            "model_sigma_px",
            "min_speed_px_s",
            "gate_px",
            "settled_sigma_s",
            "teach_sigma_s",
            "floor_sigma_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not math.isfinite(self.prior_s):
            raise ValueError(f"prior_s must be finite, got {self.prior_s}")
        if not (isinstance(self.min_frames, int) and self.min_frames >= 1):
            raise ValueError(f"min_frames must be an integer >= 1, got {self.min_frames!r}")


@dataclass(frozen=True)
class TimeOffsetEstimate:
    """A camera's learnt time offset ``offset_s`` (s), its 1-sigma ``sigma_s`` and the moving
    ``frames`` it came from."""

    offset_s: float
    sigma_s: float
    frames: int


class TimeOffsetLearner:
    """One camera's time offset from the markers of a moving arm, a linear least squares in the
    offset and one image bias per segment (a throw), the biases eliminated as they come.

    Each frame is linearised at the offset its joints were looked up with (``offset_used_s``):
    the marker at ``uv_predicted`` there moves at ``velocity_px_s``, so at the offset ``o`` it is
    predicted at ``uv_predicted - velocity_px_s (o - offset_used_s)``.
    """

    def __init__(self, config: TimeOffsetConfig = TimeOffsetConfig()) -> None:
        self.config = config
        self._information = self._vector = 0.0  # the closed segments', the biases eliminated
        self._frames = 0
        self._open_segment()

    def new_segment(self) -> None:
        """A new throw: the biases of what comes next are their own."""
        H, g = self._reduced()
        self._information += H
        self._vector += g
        self._open_segment()

    def _open_segment(self) -> None:
        # Per segment, per image axis: sums of w, w v, w y; and of w v v, w v y over both axes.
        self._segment = np.zeros((2, 3))
        self._segment_vv = self._segment_vy = 0.0

    @property
    def frames(self) -> int:
        return self._frames

    @property
    def offset_s(self) -> float:
        """The offset to use now: the estimate, or the prior until there is one."""
        estimate = self.estimate()
        return self.config.prior_s if estimate is None else estimate.offset_s

    @property
    def sigma_s(self) -> float:
        estimate = self.estimate()
        return self.config.prior_sigma_s if estimate is None else estimate.sigma_s

    def estimate(self) -> TimeOffsetEstimate | None:
        """The offset learnt so far with its sigma; None before ``min_frames`` moving frames."""
        if self._frames < self.config.min_frames:
            return None
        H, g = self._reduced()
        prior = self.config.prior_sigma_s**-2
        information = prior + self._information + H
        offset = (prior * self.config.prior_s + self._vector + g) / information
        return TimeOffsetEstimate(float(offset), float(information**-0.5), self._frames)

    def add(
        self,
        *,
        uv: np.ndarray,
        uv_predicted: np.ndarray,
        velocity_px_s: np.ndarray,
        sigma_px: np.ndarray,
        offset_used_s: float,
    ) -> bool:
        """Learn from one frame of a moving arm; whether it was used (False: too slow, or fewer
        than two markers found within the gate).

        Parameters
        ----------
        uv : array-like, shape (N, 2)
            The markers as seen (NaN rows: not found), in the pixels ``uv_predicted`` is in.
        uv_predicted : array-like, shape (N, 2)
            Where the kinematics of the joints at ``stamp - offset_used_s`` put them.
        velocity_px_s : array-like, shape (N, 2)
            Their image velocity there.
        sigma_px : array-like, shape (N,)
            Each detection's 1-sigma error.
        offset_used_s : float

        Raises
        ------
        ValueError
            If the shapes disagree.
        """
        uv, pred, vel, sigma = (np.asarray(a, dtype=float) for a in (uv, uv_predicted, velocity_px_s, sigma_px))
        n = len(uv)
        if uv.shape != (n, 2) or pred.shape != (n, 2) or vel.shape != (n, 2) or sigma.shape != (n,):
            raise ValueError(
                f"expected uv, uv_predicted, velocity_px_s (N, 2) and sigma_px (N,), got "
                f"{uv.shape}, {pred.shape}, {vel.shape}, {sigma.shape}"
            )
        cfg = self.config
        seen = np.all(np.isfinite(uv), axis=1) & np.isfinite(sigma)
        speed = np.linalg.norm(vel, axis=1)
        if seen.sum() < 2 or np.median(speed[seen]) < cfg.min_speed_px_s:
            return False
        # At the current offset, what is left is the segment's bias (its mean so far) and noise.
        shift = uv - (pred - vel * (self.offset_s - offset_used_s))
        bias = self._bias()
        reference = np.median(shift[seen], axis=0) if bias is None else bias
        with np.errstate(invalid="ignore"):
            used = seen & (np.linalg.norm(shift - reference, axis=1) <= cfg.gate_px)
        if used.sum() < 2:
            return False
        w = 1.0 / (sigma[used] ** 2 + cfg.model_sigma_px**2)
        v = vel[used]
        # r = v o - b - y with y = v offset_used - (uv - pred): linear in the offset o and bias b.
        y = v * offset_used_s - (uv[used] - pred[used])
        wv = w[:, None] * v
        self._segment += np.stack([np.full(2, w.sum()), wv.sum(axis=0), (w[:, None] * y).sum(axis=0)], axis=1)
        self._segment_vv += float(np.sum(wv * v))
        self._segment_vy += float(np.sum(wv * y))
        self._frames += 1
        return True

    def _bias(self) -> np.ndarray | None:
        """(2,): this segment's bias at the current offset; None before its first frame."""
        s1, sv, sy = self._segment.T
        if np.any(s1 <= 0.0):
            return None
        return (sv * self.offset_s - sy) / s1

    def _reduced(self) -> tuple[float, float]:
        """This segment's information and vector on the offset, its bias eliminated."""
        s1, sv, sy = self._segment.T
        safe = np.where(s1 > 0.0, s1, 1.0)
        H = self._segment_vv - float(np.sum(np.where(s1 > 0.0, sv**2 / safe, 0.0)))
        g = self._segment_vy - float(np.sum(np.where(s1 > 0.0, sv * sy / safe, 0.0)))
        return H, g
