"""Stereo triangulation of one ball centre from two pixel detections (thesis 5.2, eq. 4-12).

Each camera gives ``lambda [u, v, 1]^T = P [X, Y, Z, 1]^T`` (eq. 4-5). Stacking both and moving
the unknowns to the left gives the 6x5 linear system ``A C = B`` of eq. 12 in
``C = [X, Y, Z, lambda1, lambda2]``, solved by least squares as the thesis does with ``A \\ B``.

Deviation from the thesis: before solving, each camera's three rows of eq. 12 are multiplied by
``inv(P[:, :3])``. That leaves the exact solution of noise-free detections unchanged, but turns the
least-squares residual of a camera into ``lambda d - (p - c)``, with ``c`` the camera centre and
``d`` the ray through the pixel, so the fit minimises the squared distances (in metres) from the
point to the two rays. Solved in raw pixels, as printed, the residual is that distance stretched
by K (~500 px per metre across the image, 1 along the optical axis), and after the free choice of
lambda it keeps only the part of the pixel error orthogonal to [u, v, 1]: with u, v in the hundreds
the image-radial part from the top-left corner costs almost nothing. With 0.3 px of noise on the
thesis cameras that gave errors up to 0.4 m, where OpenCV's DLT and this form stay within 5 cm.

Pixel convention: (u, v) are pixel coordinates of the same image the projection matrix maps to,
u the column and v the row, row 0 at the top of the image. Thesis 8.2 is the trap this avoids:
Matlab counted rows from the bottom, so its v had to be flipped against ``240``. ``P = K [R | t]``
built from the project's camera convention (x right, y down, z forward) already maps to
top-origin pixels, so no flip is applied here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["triangulate", "triangulate_many"]


def _check_projection(name: str, P: np.ndarray) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    if P.shape != (3, 4):
        raise ValueError(f"{name}: expected a 3x4 projection matrix, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name}: contains non-finite values")
    if np.linalg.matrix_rank(P[:, :3]) < 3:
        raise ValueError(f"{name}: left 3x3 block is singular, not a finite projective camera")
    return P


def _check_pixels(name: str, uv: np.ndarray, ndim: int) -> np.ndarray:
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != ndim or uv.shape[-1] != 2:
        expected = "(2,)" if ndim == 1 else "(N, 2)"
        raise ValueError(f"{name}: expected pixel coordinates of shape {expected}, got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise ValueError(f"{name}: contains non-finite values")
    return uv


class _Pair:
    """What eq. 12 takes from a pair of cameras alone, checked and derived once per pair."""

    def __init__(self, P_a: np.ndarray, P_b: np.ndarray) -> None:
        self.P_a = _check_projection("P_a", P_a)
        self.P_b = _check_projection("P_b", P_b)
        W = np.zeros((6, 6))
        W[0:3, 0:3] = np.linalg.inv(self.P_a[:, :3])
        W[3:6, 3:6] = np.linalg.inv(self.P_b[:, :3])
        self.W = W
        self.B = W @ np.concatenate([self.P_a[:, 3], self.P_b[:, 3]])
        # lambda is the point's depth up to the scale of P; the sign of det(P[:, :3]) fixes the
        # sign of that scale (Hartley & Zisserman 6.2.3), so this holds for any P, not only K [R | t].
        self.depth_signs = np.array([np.sign(np.linalg.det(self.P_a[:, :3])), np.sign(np.linalg.det(self.P_b[:, :3]))])
        self.same_centre = _same_centre(self.B)

    def system(self, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray:
        """Eq. 12's A for N detection pairs, rows scaled by inv(P[:, :3]): shape (N, 6, 5)."""
        n = uv_a.shape[0]
        A = np.zeros((n, 6, 5))
        A[:, 0:3, 0:3] = -self.P_a[:, :3]
        A[:, 3:6, 0:3] = -self.P_b[:, :3]
        A[:, 0:2, 3] = uv_a
        A[:, 2, 3] = 1.0
        A[:, 3:5, 4] = uv_b
        A[:, 5, 4] = 1.0
        return self.W @ A

    def in_front(self, lambdas: np.ndarray) -> np.ndarray:
        """Whether the solved point lies in front of both cameras, for ``lambdas`` of shape (N, 2)."""
        return np.all(lambdas * self.depth_signs > 0.0, axis=-1)


# The controller triangulates every frame pair with the same two cameras: their checks (an SVD
# each) and inverses are kept for the last few pairs seen, keyed by the matrices' bytes.
_PAIRS: dict[bytes, _Pair] = {}
_PAIRS_KEPT = 8


def _pair(P_a: np.ndarray, P_b: np.ndarray) -> _Pair:
    P_a, P_b = np.asarray(P_a), np.asarray(P_b)
    # dtype and shape in the key too: the same bytes as another shape must not pass its checks.
    key = repr((P_a.dtype.str, P_a.shape, P_b.dtype.str, P_b.shape)).encode() + P_a.tobytes() + P_b.tobytes()
    pair = _PAIRS.get(key)
    if pair is None:
        pair = _Pair(P_a, P_b)  # raises on a bad matrix: nothing is kept then
        if len(_PAIRS) >= _PAIRS_KEPT:
            _PAIRS.pop(next(iter(_PAIRS)))
        _PAIRS[key] = pair
    return pair


def _same_centre(B: np.ndarray) -> bool:
    """Whether both cameras sit at one point; ``B`` of the metric system is ``-[c_a, c_b]``."""
    c_a, c_b = B[:3], B[3:]
    scale = max(np.linalg.norm(c_a), np.linalg.norm(c_b))
    return bool(np.linalg.norm(c_a - c_b) <= 8.0 * np.finfo(float).eps * scale)


def triangulate(P_a: np.ndarray, P_b: np.ndarray, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray | None:
    """The world point seen at pixel ``uv_a`` by camera ``P_a`` and at ``uv_b`` by ``P_b``.

    Parameters
    ----------
    P_a, P_b : array-like, shape (3, 4)
        Projection matrices ``K [R | t]`` mapping world points to pixels.
    uv_a, uv_b : array-like, shape (2,)
        Pixel (column, row) with row 0 at the top, as ``P`` maps to.

    Returns
    -------
    p_world : ndarray, shape (3,), or None
        The least-squares solution of eq. 12; None when the geometry gives no point: eq. 12 has
        rank < 5 (the two rays are parallel, e.g. the same line), both cameras share one centre
        (no baseline, the rays meet only there), or the solution is not in front of both cameras.

    Raises
    ------
    ValueError
        If an argument has the wrong shape, holds non-finite values, or a ``P`` is not a finite
        camera.
    """
    pair = _pair(P_a, P_b)
    uv_a = _check_pixels("uv_a", uv_a, 1)
    uv_b = _check_pixels("uv_b", uv_b, 1)
    A = pair.system(uv_a[None], uv_b[None])
    C, _, rank, _ = np.linalg.lstsq(A[0], pair.B, rcond=None)
    if rank < 5 or pair.same_centre or not pair.in_front(C[None, 3:])[0]:
        return None
    return C[:3]


def triangulate_many(
    P_a: np.ndarray, P_b: np.ndarray, uv_a: np.ndarray, uv_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``triangulate`` for N detection pairs at once, through one batched SVD.

    Parameters
    ----------
    P_a, P_b : array-like, shape (3, 4)
        Projection matrices, shared by all pairs.
    uv_a, uv_b : array-like, shape (N, 2)
        Pixel (column, row) with row 0 at the top; row k of both is one pair.

    Returns
    -------
    p_world : ndarray, shape (N, 3)
        The points; NaN rows where ``triangulate`` would return None, so that ignoring ``valid``
        fails loudly rather than yielding a plausible point (select with ``p_world[valid]``).
    valid : ndarray of bool, shape (N,)

    Raises
    ------
    ValueError
        If an argument has the wrong shape, the pair counts differ, an argument holds non-finite
        values, or a ``P`` is not a finite camera.
    """
    pair = _pair(P_a, P_b)
    uv_a = _check_pixels("uv_a", uv_a, 2)
    uv_b = _check_pixels("uv_b", uv_b, 2)
    if uv_a.shape != uv_b.shape:
        raise ValueError(f"uv_a and uv_b: expected the same number of pairs, got {uv_a.shape} and {uv_b.shape}")
    A, B = pair.system(uv_a, uv_b), pair.B
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    # The rank threshold np.linalg.lstsq uses with rcond=None, so both functions agree.
    tol = s[:, :1] * np.finfo(float).eps * max(A.shape[1:])
    full = np.count_nonzero(s > tol, axis=1) == 5
    s_inv = np.divide(1.0, s, out=np.zeros_like(s), where=full[:, None])
    C = np.einsum("nji,nj,nkj,k->ni", Vt, s_inv, U, B)
    valid = full & pair.in_front(C[:, 3:]) & (not pair.same_centre)
    p_world = np.where(valid[:, None], C[:, :3], np.nan)
    return p_world, valid
