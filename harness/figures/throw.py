"""The thesis's result figures (chapter 7, figs. 11-19) for one throw of a run, and its joint motion;
each says what is missing instead of failing."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from matplotlib.patches import Circle

from protocol.conventions import CAMERA_IDS
from vision_controller.perception.color import segment_green
from world_server.cell.layout import CATCH_PLANE_X_M, CATCH_RADIUS_M

from ..rundata import RunData, ThrowRecord
from .canvas import MEASURED, TRUE, figure, image_axes, image_size, legend, noise_text, note, project_world, save
from .gripper import contact_text, draw_gripper_in_plane, draw_gripper_views, gripper_moment, has_gripper
from .joints import draw_joint_motion

__all__ = ["draw_throw_figures"]

log = logging.getLogger("harness.figures")


def _measured_uv(record: ThrowRecord, cam: str) -> tuple[np.ndarray, np.ndarray]:
    """Frames (N,) and centroids (N, 2) the controller measured in ``cam``."""
    rows = [(t.frame, getattr(t, f"uv_{cam}")) for t in record.traces if getattr(t, f"uv_{cam}") is not None]
    return np.array([f for f, _ in rows], dtype=int), np.array([uv for _, uv in rows]).reshape(-1, 2)


def _true_uv(data: RunData, record: ThrowRecord, cam: str) -> tuple[np.ndarray, np.ndarray]:
    """Frames (N,) and noise-free projections (N, 2) of the true ball centre in ``cam``."""
    camera = data.cameras.get(cam)
    if camera is None or not record.truth:
        return np.zeros(0, dtype=int), np.zeros((0, 2))
    frames, uv = [], []
    for truth in record.truth:
        projected = project_world(camera, truth.ball_world[None])
        if len(projected):
            frames.append(truth.frame)
            uv.append(projected[0])
    return np.array(frames, dtype=int), np.array(uv).reshape(-1, 2)


def _truth_xyz(record: ThrowRecord, field: str) -> np.ndarray:
    return np.array([getattr(t, field) for t in record.truth]).reshape(-1, 3)


def _reconstructed(record: ThrowRecord) -> tuple[np.ndarray, np.ndarray]:
    rows = [(t.frame, t.p_world) for t in record.traces if t.p_world is not None]
    return np.array([f for f, _ in rows], dtype=int), np.array([p for _, p in rows]).reshape(-1, 3)


def _crossing(record: ThrowRecord) -> np.ndarray | None:
    return None if record.end is None else record.end.crossing_world


def _throw_title(record: ThrowRecord, what: str) -> str:
    if record.end is None:
        outcome = "unfinished"
    else:
        end = record.end
        outcome = f"{'caught' if record.caught else 'missed'}, {end.reason}"
        if end.caught_geometric is not None:
            # The real cell: ``caught`` is the physical verdict, the miss distance the geometric one's.
            outcome = f"{'caught' if end.caught else f'missed, {end.miss_reason}'}; geometrically "
            outcome += "caught" if end.caught_geometric else "missed"
        if record.miss_m is not None:
            outcome += f", miss {1e3 * record.miss_m:.1f} mm"
    return f"Throw {record.throw_id} ({outcome}): {what}"


def _image_trajectory(ax, data: RunData, record: ThrowRecord, cam: str, labels: tuple[str, str], *style, **kw):
    """``cam``'s image with the true ball centre's projection (line) and the measured centroids
    (``style``, ``kw``), labelled ``labels``; returns (true frames, true uv, frames, measured uv)."""
    width, height = image_size(data, cam)
    image_axes(ax, width, height)
    true_frames, true_uv = _true_uv(data, record, cam)
    frames, uv = _measured_uv(record, cam)
    if len(true_uv):
        ax.plot(true_uv[:, 0], true_uv[:, 1], "-", color=TRUE, lw=1.5, label=labels[0])
    if len(uv):
        ax.plot(uv[:, 0], uv[:, 1], *style, color=MEASURED, label=labels[1], **kw)
    if not len(uv) and not len(true_uv):
        note(ax, "no detections and no ground truth")
    return true_frames, true_uv, frames, uv


def _fig11(data: RunData, record: ThrowRecord, *, path: Path, written: list[Path]) -> None:
    fig, axes = figure(1, 2, (11, 4.6))
    for ax, cam in zip(axes[0], CAMERA_IDS):
        labels = ("true ball centre (projected)", "detected centroid")
        *_, uv = _image_trajectory(ax, data, record, cam, labels, "o", ms=4, mfc="none")
        if len(uv):
            ax.plot(*uv[0], ">", color=MEASURED, ms=7, label="first detection")
        ax.set_title(f"{cam}: ball in the image ({len(uv)} detections)")
        legend(ax, loc="lower right")
    fig.suptitle(_throw_title(record, "image trajectories (thesis fig. 11)"))
    save(fig, path, written)


def _fig12(record: ThrowRecord, path: Path, written: list[Path]) -> None:
    if not record.images:
        log.info("throw %d has no kept camera image: %s not drawn", record.throw_id, path.name)
        return
    frame = min(record.images)
    images = record.images[frame]
    cams = sorted(images)
    traces = {t.frame: t for t in record.traces}
    fig, axes = figure(2, len(cams), (5.2 * len(cams), 7.6))
    for col, cam in enumerate(cams):
        pixels = images[cam].pixels()
        mask = segment_green(pixels)
        raw_ax, mask_ax = axes[0][col], axes[1][col]
        raw_ax.imshow(pixels, interpolation="nearest")
        mask_ax.imshow(mask, cmap="gray", interpolation="nearest")
        raw_ax.set_title(f"{cam}, frame {frame}: camera image")
        mask_ax.set_title(f"{cam}: after segmentation ({int(mask.sum())} ball pixels)")
        trace = traces.get(frame)
        uv = None if trace is None else getattr(trace, f"uv_{cam}", None)
        for ax in (raw_ax, mask_ax):
            ax.set_xlabel("u (px)")
            ax.set_ylabel("v (px)")
            if uv is not None:
                # A ring, not a cross: the ball under it stays visible.
                ax.plot(
                    *uv,
                    "o",
                    color="tab:red",
                    mfc="none",
                    ms=16,
                    mew=1.2,
                    label=f"detected centroid ({uv[0]:.1f}, {uv[1]:.1f}) px",
                )
                legend(ax, loc="lower right")
    fig.suptitle(_throw_title(record, "feature point extraction by thresholding (thesis fig. 12)"))
    save(fig, path, written)


def _fig_trajectory(record: ThrowRecord, *, plane: str, path: Path, written: list[Path], number: int) -> None:
    """Reconstructed vs true trajectory in the XY (``plane="y"``) or XZ (``"z"``) plane, and the
    reconstruction error of that coordinate underneath."""
    axis = {"y": 1, "z": 2}[plane]
    name = plane.upper()
    fig, axes = figure(2, 1, (8.5, 6.8))
    ax, err_ax = axes[0][0], axes[1][0]
    truth = _truth_xyz(record, "ball_world")
    frames, p_world = _reconstructed(record)
    if len(truth):
        ax.plot(truth[:, 0], truth[:, axis], "-", color=TRUE, lw=1.5, label="simulated (ground truth)")
    if len(p_world):
        ax.plot(p_world[:, 0], p_world[:, axis], ".-", color=MEASURED, lw=0.8, ms=6, label="3-D reconstruction")
    crossing = _crossing(record)
    if crossing is not None:
        ax.plot(crossing[0], crossing[axis], "*", color="k", ms=12, label="true crossing")
    ax.axvline(CATCH_PLANE_X_M, color="0.3", ls="--", lw=1, label=f"catch plane X = {CATCH_PLANE_X_M:g} m")
    if not len(truth) and not len(p_world):
        note(ax, "no trajectory recorded")
    ax.invert_xaxis()  # the ball flies toward -X: read the flight left to right
    ax.set_xlabel("X (m)")
    ax.set_ylabel(f"{name} (m)")
    ax.set_title(f"Ball trajectory in the X{name} plane")
    ax.grid(alpha=0.3)
    legend(ax)

    truth_by_frame = {t.frame: t.ball_world for t in record.truth}
    pairs = [(p, truth_by_frame[f]) for f, p in zip(frames, p_world) if f in truth_by_frame]
    if pairs:
        rec, true = np.array([p for p, _ in pairs]), np.array([t for _, t in pairs])
        err_ax.plot(true[:, 0], 1e3 * (rec[:, axis] - true[:, axis]), ".-", color=MEASURED)
        err_ax.axhline(0, color="0.5", lw=0.8)
    else:
        note(err_ax, "no reconstructed sample with a matching ground truth")
    err_ax.axvline(CATCH_PLANE_X_M, color="0.3", ls="--", lw=1)
    err_ax.invert_xaxis()
    err_ax.set_xlabel("X (m, true)")
    err_ax.set_ylabel(f"{name} reconstructed − true (mm)")
    err_ax.set_title(f"Reconstruction error in {name}")
    err_ax.grid(alpha=0.3)
    fig.suptitle(_throw_title(record, f"3-D reconstruction, X{name} plane (thesis fig. {number})"))
    save(fig, path, written)


def _fig15(record: ThrowRecord, path: Path, written: list[Path]) -> None:
    start = record.start
    true = [start.x0, start.y0, start.z0, start.v0, np.degrees(start.theta), np.degrees(start.phi)]
    labels = ["x0 (m)", "y0 (m)", "z0 (m)", "v0 (m/s)", "θ (deg)", "φ (deg)"]
    estimated = [(t.samples, t.estimate) for t in record.traces if t.estimate is not None]
    samples = np.array([n for n, _ in estimated], dtype=int)
    values = np.array([e for _, e in estimated]).reshape(-1, 6)
    values[:, 4:] = np.degrees(values[:, 4:])
    fig, axes = figure(2, 3, (12, 6.4))
    for i, ax in enumerate(axes.flat):
        ax.axhline(true[i], color="tab:red", ls="--", lw=1.2, label=f"set value {true[i]:.4g}")
        if len(samples):
            ax.plot(samples, values[:, i], "o-", color="tab:blue", ms=4, lw=1, label="identified")
        else:
            note(ax, "no identification (too few samples)")
        ax.set_xlabel("samples used")
        ax.set_ylabel(labels[i])
        ax.set_title(labels[i].split()[0])
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
        legend(ax)
    fig.suptitle(_throw_title(record, "system identification vs samples (thesis fig. 15)"))
    save(fig, path, written)


def _catch_plane(ax, record: ThrowRecord, yz: np.ndarray) -> None:
    """The catch plane (world Y, Z, m): the TCP's track, the predicted grasp points ``yz`` (N, 2)
    and the true crossing."""
    tcp = _truth_xyz(record, "tcp_world")
    crossing = _crossing(record)
    if len(tcp):
        ax.plot(tcp[:, 1], tcp[:, 2], "-", color="tab:blue", lw=1.5, label="TCP track")
        ax.plot(tcp[0, 1], tcp[0, 2], "s", color="tab:blue", ms=6, label="TCP at release")
    if len(yz):
        ax.plot(yz[:, 0], yz[:, 1], "o", color="tab:red", mfc="none", ms=6, label=f"predicted grasp ({len(yz)})")
    if crossing is not None:
        ax.plot(crossing[1], crossing[2], "*", color="tab:red", ms=14, label="true crossing")
    if not len(tcp) and not len(yz):
        note(ax, "no TCP track and no prediction")
    ax.set_xlabel("Y (m)")
    ax.set_ylabel("Z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"Catch plane X = {CATCH_PLANE_X_M:g} m")
    ax.grid(alpha=0.3)


def _crossing_zoom(fig, zoom, *, record: ThrowRecord, yz: np.ndarray, samples: np.ndarray) -> None:
    """Predicted grasp points and the TCP around the true crossing (mm), with the catch radius."""
    crossing = _crossing(record)
    if crossing is None:
        reason = "unfinished" if record.end is None else record.end.reason
        note(zoom, f"the ball never crossed the catch plane ({reason}):\nno true crossing to zoom on")
    else:
        centre = crossing[1:]
        zoom.add_patch(Circle((0, 0), 1e3 * CATCH_RADIUS_M, fill=False, color="0.4", ls="--"))
        # Zoomed to the data, as small as the offsets are: the catch circle may lie outside.
        extent_mm = 0.5
        if len(yz):
            offsets = 1e3 * (yz - centre)
            points = zoom.scatter(
                offsets[:, 0], offsets[:, 1], c=samples, cmap="viridis", s=30, zorder=3, label="predicted grasp"
            )
            fig.colorbar(points, ax=zoom, label="samples used")
            extent_mm = max(extent_mm, 1.15 * float(np.abs(offsets).max()))
        if record.end.tcp_world is not None:
            tcp_mm = 1e3 * (record.end.tcp_world[1:] - centre)
            zoom.plot(*tcp_mm, "x", color="tab:blue", ms=10, mew=2, label="TCP at the crossing")
            extent_mm = max(extent_mm, 1.15 * float(np.abs(tcp_mm).max()))
        zoom.plot(0, 0, "*", color="tab:red", ms=14, label="true crossing")
        zoom.set_xlim(-extent_mm, extent_mm)
        zoom.set_ylim(-extent_mm, extent_mm)
        zoom.set_aspect("equal")
        legend(zoom, loc="upper right")
    zoom.set_xlabel("ΔY from the true crossing (mm)")
    zoom.set_ylabel("ΔZ from the true crossing (mm)")
    zoom.set_title(f"Around the true crossing (catch radius {1e3 * CATCH_RADIUS_M:g} mm)")
    zoom.grid(alpha=0.3)


def _fig16(record: ThrowRecord, *, predictions: list[dict], path: Path, written: list[Path]) -> None:
    """The catch plane and the crossing (thesis fig. 16); with the real cell's gripper also the
    gripper at the ball's first contact, in the plane and in its own frame."""
    yz = np.array([[p["Y_P"], p["Z_P"]] for p in predictions]).reshape(-1, 2)
    samples = np.array([p["samples"] for p in predictions], dtype=int)
    what = "predicted grasp points and tracking (thesis fig. 16)"
    if not has_gripper(record):
        fig, axes = figure(1, 2, (12, 5.4))
        ax, zoom = axes[0]
        _catch_plane(ax, record, yz)
        legend(ax)
        _crossing_zoom(fig, zoom, record=record, yz=yz, samples=samples)
        fig.suptitle(_throw_title(record, what))
        save(fig, path, written)
        return
    fig, axes = figure(2, 2, (13, 11))
    (ax, zoom), (side_ax, front_ax) = axes
    moment = gripper_moment(record)
    _catch_plane(ax, record, yz)
    if moment is not None:
        draw_gripper_in_plane(ax, moment, None if record.end is None else record.end.contact_link)
    legend(ax, fontsize=7)
    _crossing_zoom(fig, zoom, record=record, yz=yz, samples=samples)
    draw_gripper_views(side_ax, front_ax, record=record, moment=moment)
    fig.suptitle(_throw_title(record, f"{what}, the gripper and its contact") + f"\n{contact_text(record.end)}")
    save(fig, path, written)


def _fig17(
    record: ThrowRecord, *, predictions: list[dict], by_samples: list[dict], path: Path, written: list[Path]
) -> None:
    fig, axes = figure(1, 2, (12, 4.6))
    ax, run_ax = axes[0]
    rows = [(p["samples"], p["error_m"]) for p in predictions if p["error_m"] is not None]
    if rows:
        ax.plot([n for n, _ in rows], [1e3 * e for _, e in rows], "o-", color="tab:blue", ms=5)
    else:
        note(ax, "no prediction with a true crossing to compare")
    ax.set_xlabel("samples used")
    ax.set_ylabel("|predicted − true| grasp point (mm)")
    ax.set_title(f"Throw {record.throw_id}")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    if by_samples:
        n = [row["samples"] for row in by_samples]
        most = max(row["count"] for row in by_samples)
        run_ax.plot(n, [1e3 * row["median_m"] for row in by_samples], "o-", color="tab:blue", label="median")
        run_ax.plot(n, [1e3 * row["max_m"] for row in by_samples], "^--", color="tab:red", label="max")
        run_ax.set_title(f"Whole run (up to {most} throws per sample count)")
        legend(run_ax)
    else:
        note(run_ax, "no prediction in the run")
        run_ax.set_title("Whole run")
    run_ax.set_xlabel("samples used")
    run_ax.set_ylabel("prediction error (mm)")
    run_ax.set_ylim(bottom=0)
    run_ax.grid(alpha=0.3)
    fig.suptitle("Prediction error of the grasp point vs samples used (thesis fig. 17)")
    save(fig, path, written)


def _fig_noise(data: RunData, record: ThrowRecord, *, cam: str, path: Path, written: list[Path], number: int) -> None:
    fig, axes = figure(1, 2, (12, 4.6))
    ax, res_ax = axes[0]
    labels = ("without noise (true projection)", "measured by the controller")
    true_frames, true_uv, frames, uv = _image_trajectory(ax, data, record, cam, labels, ".-", lw=0.8, ms=6)
    ax.set_title(f"{cam}: image trajectory")
    legend(ax, loc="lower right")

    true_by_frame = dict(zip(true_frames.tolist(), true_uv))
    pairs = [(f, m - true_by_frame[f]) for f, m in zip(frames.tolist(), uv) if f in true_by_frame]
    if pairs:
        f = [p for p, _ in pairs]
        residual = np.array([r for _, r in pairs])
        res_ax.plot(f, residual[:, 0], "o-", ms=4, label="Δu")
        res_ax.plot(f, residual[:, 1], "s-", ms=4, label="Δv")
        rms = float(np.sqrt(np.mean(residual**2)))
        res_ax.set_title(f"Measured − true centroid (rms {rms:.2f} px per axis)")
        res_ax.axhline(0, color="0.5", lw=0.8)
        legend(res_ax)
    else:
        note(res_ax, "no measured centroid with a matching ground truth")
        res_ax.set_title("Measured − true centroid")
    res_ax.set_xlabel("frame")
    res_ax.set_ylabel("centroid error (px)")
    res_ax.grid(alpha=0.3)
    fig.suptitle(_throw_title(record, f"robustness, {cam} (thesis fig. {number})") + f"\n{noise_text(data.settings)}")
    save(fig, path, written)


def draw_throw_figures(data: RunData, record: ThrowRecord, *, report: dict, out_dir: Path) -> list[Path]:
    """Figures 11-19 and the joint motion of ``record`` (one throw of ``data``, whose report is
    ``report``) in ``out_dir``.

    fig12 needs a kept camera image of that throw and is skipped (logged) without one.
    """
    written: list[Path] = []
    predictions = next(t for t in report["throws"] if t["throw_id"] == record.throw_id)["predictions"]
    _fig11(data, record, path=out_dir / "fig11_image_trajectories.png", written=written)
    _fig12(record, out_dir / "fig12_segmentation.png", written)
    _fig_trajectory(record, plane="y", path=out_dir / "fig13_trajectory_xy.png", written=written, number=13)
    _fig_trajectory(record, plane="z", path=out_dir / "fig14_trajectory_xz.png", written=written, number=14)
    _fig15(record, out_dir / "fig15_identification.png", written)
    _fig16(record, predictions=predictions, path=out_dir / "fig16_catch_plane.png", written=written)
    by_samples = report["summary"]["prediction_error_by_samples"]
    _fig17(
        record,
        predictions=predictions,
        by_samples=by_samples,
        path=out_dir / "fig17_prediction_error.png",
        written=written,
    )
    _fig_noise(data, record, cam="cam2", path=out_dir / "fig18_noise_cam2.png", written=written, number=18)
    _fig_noise(data, record, cam="cam3", path=out_dir / "fig19_noise_cam3.png", written=written, number=19)
    title = _throw_title(record, "the arm's joint speeds and accelerations against their limits")
    draw_joint_motion(record, title=title, path=out_dir / "joint_speed_acceleration.png", written=written)
    return written
