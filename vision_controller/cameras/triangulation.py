"""Stereo triangulation of one ball centre from two pixel detections (thesis 5.2, eq. 4-12), in
metres to the rays (``docs/catcher.md``, triangulation)."""

from __future__ import annotations

import numpy as np

__all__ = ["StereoPair", "triangulate"]


def _check_projection(name: str, P: np.ndarray) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    if P.shape != (3, 4):
        raise ValueError(f"{name}: expected a 3x4 projection matrix, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name}: contains non-finite values")
    if np.linalg.matrix_rank(P[:, :3]) < 3:
        raise ValueError(f"{name}: left 3x3 block is singular, not a finite projective camera")
    return P


def _check_pixels(name: str, uv: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, dtype=float)
    if uv.shape != (2,):
        raise ValueError(f"{name}: expected pixel coordinates of shape (2,), got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise ValueError(f"{name}: contains non-finite values")
    return uv


def _same_centre(B: np.ndarray) -> bool:
    """Whether both cameras sit at one point; ``B`` of the metric system is ``-[c_a, c_b]``."""
    c_a, c_b = B[:3], B[3:]
    scale = max(np.linalg.norm(c_a), np.linalg.norm(c_b))
    return bool(np.linalg.norm(c_a - c_b) <= 8.0 * np.finfo(float).eps * scale)


class StereoPair:
    """Two cameras as eq. 12 takes them, checked and derived once: ``triangulate`` a frame pair's
    detections with ``pair.triangulate(uv_a, uv_b)``.

    Parameters
    ----------
    P_a, P_b : array-like, shape (3, 4)
        Projection matrices ``K [R | t]`` mapping world points to pixels.

    Raises
    ------
    ValueError
        If a ``P`` has the wrong shape or is not a finite camera.
    """

    def __init__(self, P_a: np.ndarray, P_b: np.ndarray) -> None:
        self.P_a = _check_projection("P_a", P_a)
        self.P_b = _check_projection("P_b", P_b)
        W = np.zeros((6, 6))
        W[0:3, 0:3] = np.linalg.inv(self.P_a[:, :3])
        W[3:6, 3:6] = np.linalg.inv(self.P_b[:, :3])
        self._W = W
        self._B = W @ np.concatenate([self.P_a[:, 3], self.P_b[:, 3]])
        # lambda is the point's depth up to the scale of P; the sign of det(P[:, :3]) fixes the
        # sign of that scale (Hartley & Zisserman 6.2.3), so this holds for any P, not only K [R | t].
        self._depth_signs = np.array([np.sign(np.linalg.det(self.P_a[:, :3])), np.sign(np.linalg.det(self.P_b[:, :3]))])
        self._same_centre = _same_centre(self._B)

    def _system(self, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray:
        """Eq. 12's A, rows scaled by inv(P[:, :3]): shape (6, 5)."""
        A = np.zeros((6, 5))
        A[0:3, 0:3] = -self.P_a[:, :3]
        A[3:6, 0:3] = -self.P_b[:, :3]
        A[0:2, 3] = uv_a
        A[2, 3] = 1.0
        A[3:5, 4] = uv_b
        A[5, 4] = 1.0
        return self._W @ A

    def triangulate(self, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray | None:
        """The world point seen at pixel ``uv_a`` by camera a and at ``uv_b`` by camera b.

        Parameters
        ----------
        uv_a, uv_b : array-like, shape (2,)
            Pixel (column, row) with row 0 at the top, as ``P`` maps to.

        Returns
        -------
        p_world : ndarray, shape (3,), or None
            The least-squares solution of eq. 12; None when the geometry gives no point: eq. 12
            has rank < 5 (the two rays are parallel, e.g. the same line), both cameras share one
            centre (no baseline, the rays meet only there), or the solution is not in front of
            both cameras.

        Raises
        ------
        ValueError
            If a pixel has the wrong shape or holds non-finite values.
        """
        uv_a = _check_pixels("uv_a", uv_a)
        uv_b = _check_pixels("uv_b", uv_b)
        C, _, rank, _ = np.linalg.lstsq(self._system(uv_a, uv_b), self._B, rcond=None)
        if rank < 5 or self._same_centre or not np.all(C[3:] * self._depth_signs > 0.0):
            return None
        return C[:3]


def triangulate(P_a: np.ndarray, P_b: np.ndarray, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray | None:
    """``StereoPair(P_a, P_b).triangulate(uv_a, uv_b)``: one point from one pair of cameras."""
    return StereoPair(P_a, P_b).triangulate(uv_a, uv_b)
