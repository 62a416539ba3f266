"""Throughput on the same seeded throws, in one run: the render-and-physics bound, lockstep --jobs 1
and --jobs N, their ratios and where the world's time goes, per profile. Method: docs/speed.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.evaluation import evaluate
from harness.rundata import RunData
from harness.settings import RunSettings
from vision_controller.config import Learning
from world_server.cell.layout import CAMERA_IDS
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import Throw
from world_server.imaging.camera_model import CameraMode
from world_server.lab import Lab
from world_server.robot.command_schedule import Command
from world_server.task.episode import Episode, ThrowResult

# Timing is all a parallel run may change in a report.
TIMING = {"controller_frame_pair_ms", "stage_median_ms", "wall_s", "throws_per_minute"}


@dataclass(frozen=True)
class Case:
    """A profile, run with its own pipeline (``RunSettings``: the thesis's in its lab, the drag
    catcher in the real cell)."""

    profile: Profile
    # The drag catcher learns across throws unless told not to: per throw, so that --jobs N can
    # give the one-job run's results (docs/speed.md).
    learning: Learning = Learning.PER_THROW


CASES = {profile: Case(profile) for profile in Profile}


def run_settings(case: Case, throws: int, seed: int, jobs: int = 1) -> RunSettings:
    return RunSettings(
        throws=throws,
        seed=seed,
        profile=case.profile,
        cameras=CameraMode.IDEAL,  # the bound renders the world's own pinholes (docs/speed.md)
        learning=case.learning,
        jobs=jobs,
    )


@dataclass
class Bound:
    """The bound's figures: frames rendered (pairs), seconds in all, of them rendering and physics,
    and how each throw ended."""

    frames: int = 0
    seconds: float = 0.0
    cpu_s: float = 0.0
    render_s: float = 0.0
    physics_s: float = 0.0
    results: list[ThrowResult] = dataclasses.field(default_factory=list)


def _throw(record) -> Throw:
    s = record.start
    return Throw(s.x0, s.y0, s.z0, s.v0, s.theta, s.phi)  # the floats the world sent: its throw exactly


def bound(case: Case, data: RunData, seed: int, replay: bool = True) -> Bound:
    """Render and simulate the throws of ``data`` as its world did (``seed``: the world's), the
    commands of its controller replayed (``replay``) or the arm held still; timed."""
    cell = CellConfig.for_profile(case.profile)
    out = Bound()
    with Lab(cell) as lab:
        lab.warm_up()  # as the world does before its first throw (untimed there too: it waits for its peers)
        for record in data.finished:
            commands = {}
            if replay:
                for c in record.commands:  # as the world took them (server._on_command)
                    commands[c.frame] = Command(c.throw_id, c.frame, np.deg2rad(c.q_deg), c.t_arrive_s, c.t_close_s)
            started, cpu_started = time.perf_counter(), time.process_time()
            episode = Episode(lab, cell, record.throw_id, _throw(record), seed)
            frame, outcome = 0, None
            while outcome is None:
                if episode.streaming:
                    episode.frames += 1
                    t = time.perf_counter()
                    for cam in CAMERA_IDS:
                        lab.render(cam)
                    out.render_s += time.perf_counter() - t
                    out.frames += 1
                    # Submitted at the frame, the command takes effect at its effect step, where the
                    # lockstep world would have waited for it.
                    if frame in commands:
                        episode.submit(commands[frame])
                t = time.perf_counter()
                for _ in range(cell.steps_per_frame):
                    if (outcome := episode.step()) is not None:
                        break
                out.physics_s += time.perf_counter() - t
                frame += 1
            out.seconds += time.perf_counter() - started
            out.cpu_s += time.process_time() - cpu_started
            out.results.append(outcome)
    return out


def _reproduces(data: RunData, b: Bound) -> bool:
    """Whether every throw of the bound ended exactly as in the run (reason, frames, verdict, miss)."""
    for record, result in zip(data.finished, b.results, strict=True):
        miss = None if result.crossing is None else result.crossing.miss_m
        if (result.reason, result.frames, result.caught, miss) != (
            record.end.reason,
            record.end.frames,
            record.end.caught,
            record.end.miss_m,
        ):
            return False
    return True


def _results(report: dict) -> dict:
    summary = {k: v for k, v in report["summary"].items() if k not in TIMING}
    return {"throws": report["throws"], "summary": summary}


def _per_minute(throws: int, seconds: float) -> float:
    return 60.0 * throws / seconds if seconds > 0 else float("nan")


def _harness(evaluation, throws: int) -> dict:
    data, stats = evaluation.data, evaluation.data.world_stats
    # Per frame pair published, all the world's time counted (the real gripper's grip test
    # simulates on without frames), as the bound counts it.
    pairs = max(stats["stages"]["frames"], 1)
    per_pair = {k: 1e3 * v / pairs for k, v in stats["stages"]["seconds"].items()}
    per_pair["other"] = 1e3 * stats["serving_s"] / pairs - sum(per_pair.values())
    frame_pair = [float(t.stage_ms[-1]) for r in data.throws.values() for t in r.traces]
    latency_ms = 1e3 * np.asarray(stats["frame_to_command_s"]) if stats["frame_to_command_s"] else np.zeros(1)
    cache = stats["render_cache"]
    return {
        "wall_s": data.wall_s,
        "serving_s": stats["serving_s"],
        "throws_per_minute": _per_minute(throws, data.wall_s),
        "throws_per_minute_steady": _per_minute(throws, stats["serving_s"]),
        "frame_pairs": stats["stages"]["frames"],
        "frame_ticks": stats["stages"]["ticks"],
        "world_ms_per_frame_pair": per_pair,
        "command_timeouts": stats["command_timeouts"],
        "answers_missed": stats["answers_missed"],
        "render_cache_hit_rate": cache["hits"] / max(cache["hits"] + cache["misses"], 1),
        "controller_frame_pair_ms": {
            "mean": float(np.mean(frame_pair)) if frame_pair else None,
            "median": evaluation.summary["controller_frame_pair_ms"]["median"],
            "p99": evaluation.summary["controller_frame_pair_ms"]["p99"],
        },
        "controller_stage_median_ms": evaluation.summary["stage_median_ms"],
        "frame_to_command_ms": {"median": float(np.median(latency_ms)), "p99": float(np.percentile(latency_ms, 99))},
    }


def measure(case: Case, throws: int, seed: int, jobs: int) -> dict:
    """One profile: --jobs 1, the bounds on its throws, --jobs ``jobs``."""
    print(f"[{case.profile.value}] lockstep --jobs 1 ...", file=sys.stderr, flush=True)
    one = evaluate(run_settings(case, throws, seed))
    print(f"[{case.profile.value}] bound (replayed commands) and bound (arm still) ...", file=sys.stderr, flush=True)
    replayed, still = bound(case, one.data, seed), bound(case, one.data, seed, replay=False)
    print(f"[{case.profile.value}] lockstep --jobs {jobs} ...", file=sys.stderr, flush=True)
    many = evaluate(run_settings(case, throws, seed, jobs))
    n = len(one.data.finished)
    j1, jn = _harness(one, n), _harness(many, n)
    b = {
        "seconds": replayed.seconds,
        "frame_pairs": replayed.frames,
        "throws_per_minute": _per_minute(n, replayed.seconds),
        "frame_pairs_per_s": replayed.frames / replayed.seconds,
        # Below 1: the bound waited for a core (the machine was busy with more than this).
        "cpu_share": replayed.cpu_s / replayed.seconds,
        "render_ms_per_pair": 1e3 * replayed.render_s / replayed.frames,
        "physics_ms_per_frame": 1e3 * replayed.physics_s / replayed.frames,
        "reproduces_the_run": _reproduces(one.data, replayed),
        "arm_still_throws_per_minute": _per_minute(n, still.seconds),
        "arm_still_frame_pairs_per_s": still.frames / still.seconds,
    }
    return {
        "throws": n,
        "caught": one.summary["caught"],
        "bound": b,
        "jobs_1": j1,
        f"jobs_{jobs}": jn,
        "ratio_jobs_1_to_bound": j1["throws_per_minute"] / b["throws_per_minute"],
        "ratio_jobs_1_to_bound_steady": j1["throws_per_minute_steady"] / b["throws_per_minute"],
        f"speedup_jobs_{jobs}": jn["throws_per_minute"] / j1["throws_per_minute"],
        f"speedup_jobs_{jobs}_steady": jn["throws_per_minute_steady"] / j1["throws_per_minute_steady"],
        f"identical_jobs_1_and_{jobs}": _results(one.report) == _results(many.report),
    }


# -- EGL against TinyRenderer -------------------------------------------------------------------


def _frames(renderer: str, frames: int, queue) -> None:
    """In a child process: ``frames`` frames of each camera along a seeded throw, rendered plainly
    (no supersampled patch) by TinyRenderer or through the EGL plugin; (ms per frame, images)."""
    import pkgutil

    import pybullet

    from world_server.cell.throws import generate_throws, position
    from world_server.imaging.cameras import opengl_projection, opengl_view

    if renderer == "egl":
        connect = pybullet.connect

        def connect_with_egl(*args, **kwargs):  # the plugin must be there before any body is made
            client = connect(*args, **kwargs)
            plugin = pkgutil.get_loader("eglRenderer").get_filename()
            pybullet.loadPlugin(plugin, "_eglRendererPlugin", physicsClientId=client)
            return client

        pybullet.connect = connect_with_egl
    flag = pybullet.ER_BULLET_HARDWARE_OPENGL if renderer == "egl" else pybullet.ER_TINY_RENDERER
    throw = generate_throws(1, 3)[0]
    images, seconds = [], 0.0
    with Lab() as lab:
        for k in range(frames):
            lab.place_ball(position(throw, k / 30.0))
            for cam in lab.cameras.values():
                args = dict(
                    viewMatrix=opengl_view(cam.T_world_camera).T.reshape(-1).tolist(),
                    projectionMatrix=opengl_projection(cam.K, cam.width, cam.height, cam.near_m, cam.far_m)
                    .T.reshape(-1)
                    .tolist(),
                    renderer=flag,
                    shadow=0,
                    physicsClientId=lab._client,
                )
                started = time.perf_counter()
                rgba = pybullet.getCameraImage(cam.width, cam.height, **args)[2]
                seconds += time.perf_counter() - started
                images.append(np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)[:, :, :3].copy())
    queue.put((1e3 * seconds / len(images), images))


def _ball_centroid(image: np.ndarray) -> np.ndarray | None:
    r, g, b = (image[:, :, i].astype(int) for i in range(3))
    mask = (g > 150) & (r < 100) & (b < 100)
    if not mask.any():
        return None
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


def egl_comparison(frames: int = 15) -> dict:
    context = multiprocessing.get_context("spawn")
    out = {}
    for renderer in ("tiny", "egl"):
        queue = context.Queue()
        child = context.Process(target=_frames, args=(renderer, frames, queue))
        child.start()
        try:
            out[renderer] = queue.get(timeout=600)
        except Exception as exc:  # the plugin or libEGL missing: say so rather than fail the benchmark
            out[renderer] = None
            print(f"{renderer} renderer: no frames ({exc!r})", file=sys.stderr)
        child.join()
    if out["egl"] is None:
        return {"available": False}
    tiny_ms, tiny = out["tiny"]
    egl_ms, egl = out["egl"]
    differing = [float(np.any(a != b, axis=2).mean()) for a, b in zip(tiny, egl)]
    shifts = []
    for a, b in zip(tiny, egl):
        ca, cb = _ball_centroid(a), _ball_centroid(b)
        if ca is not None and cb is not None:
            shifts.append(float(np.linalg.norm(ca - cb)))
    return {
        "available": True,
        "tiny_ms_per_frame": tiny_ms,
        "egl_ms_per_frame": egl_ms,
        "pixels_differing_fraction_mean": float(np.mean(differing)),
        "mean_abs_difference": float(
            np.mean([np.abs(a.astype(int) - b.astype(int)).mean() for a, b in zip(tiny, egl)])
        ),
        "ball_centroid_shift_px_median": float(np.median(shifts)) if shifts else None,
        "ball_centroid_shift_px_max": float(max(shifts)) if shifts else None,
        "ball_seen_by_both": f"{len(shifts)} of {len(tiny)} frames",
    }


# -- the table ----------------------------------------------------------------------------------


def _machine() -> dict:
    model = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if "model name" in line
        ),
        platform.processor(),
    )
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(), "load_average": os.getloadavg()}


def table(results: dict, jobs: int) -> str:
    lines = []
    for name, r in results["profiles"].items():
        b, j1, jn = r["bound"], r["jobs_1"], r[f"jobs_{jobs}"]
        lines += [
            f"profile {name}: {r['throws']} throws ({r['caught']} caught)",
            f"  {'':34}{'throws/min':>11}{'steady':>9}{'ratio':>7}",
            f"  {'bound, render + physics':34}{b['throws_per_minute']:11.1f}{'':9}{1.0:7.2f}"
            f"   ({b['frame_pairs_per_s']:.1f} frame pairs/s; reproduces the run: {b['reproduces_the_run']})",
            f"  {'bound with the arm still':34}{b['arm_still_throws_per_minute']:11.1f}",
            f"  {'lockstep --jobs 1':34}{j1['throws_per_minute']:11.1f}{j1['throws_per_minute_steady']:9.1f}"
            f"{r['ratio_jobs_1_to_bound']:7.2f}   (steady {r['ratio_jobs_1_to_bound_steady']:.2f}x the bound)",
            f"  {f'lockstep --jobs {jobs}':34}{jn['throws_per_minute']:11.1f}{jn['throws_per_minute_steady']:9.1f}"
            f"{jn['throws_per_minute'] / b['throws_per_minute']:7.2f}   ({r[f'speedup_jobs_{jobs}']:.2f}x --jobs 1, "
            f"steady {r[f'speedup_jobs_{jobs}_steady']:.2f}x; identical results: {r[f'identical_jobs_1_and_{jobs}']})",
            "  world per frame pair [ms] (--jobs 1): "
            + ", ".join(f"{k} {v:.2f}" for k, v in j1["world_ms_per_frame_pair"].items())
            + f"; render cache hits {100 * j1['render_cache_hit_rate']:.0f}%",
            f"  bound per frame pair [ms]: render {b['render_ms_per_pair']:.2f}, "
            f"physics {b['physics_ms_per_frame']:.2f}; it had {100 * b['cpu_share']:.0f}% of a core",
            f"  controller frame pair [ms]: mean {j1['controller_frame_pair_ms']['mean']:.2f}, "
            f"median {j1['controller_frame_pair_ms']['median']:.2f}, p99 {j1['controller_frame_pair_ms']['p99']:.2f}; "
            f"frame to command as the world sees it: median {j1['frame_to_command_ms']['median']:.2f}, "
            f"p99 {j1['frame_to_command_ms']['p99']:.2f}",
            "",
        ]
    egl = results.get("egl")
    if egl is not None:
        if egl["available"]:
            lines.append(
                f"renderers, plain frame: TinyRenderer {egl['tiny_ms_per_frame']:.1f} ms, "
                f"EGL {egl['egl_ms_per_frame']:.1f} ms; {100 * egl['pixels_differing_fraction_mean']:.0f}% of "
                f"pixels differ (mean |diff| {egl['mean_abs_difference']:.1f}), ball centroid moved median "
                f"{egl['ball_centroid_shift_px_median']:.2f} px"
            )
        else:
            lines.append("renderers: the EGL plugin did not run here")
    m = results["machine"]
    lines.append(f"machine: {m['cpu']}, {m['cores']} cores, load average {m['load_average'][0]:.1f} at the start")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--throws", type=int, default=40)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--jobs", type=int, default=2, help="the parallel run's pairs (default: 2)")
    parser.add_argument("--profiles", default="thesis,real", help="comma-separated (default: thesis,real)")
    parser.add_argument("--json", type=Path, default=Path("throughput.json"), metavar="FILE")
    parser.add_argument("--egl", action="store_true", help="also compare the EGL renderer plugin with TinyRenderer")
    parser.add_argument("--camera-stages", action="store_true", help="also time real cameras by stage")
    args = parser.parse_args()
    results = {"machine": _machine(), "throws": args.throws, "seed": args.seed, "jobs": args.jobs, "profiles": {}}
    for name in args.profiles.split(","):
        results["profiles"][name] = measure(CASES[Profile(name)], args.throws, args.seed, args.jobs)
    if args.egl:
        results["egl"] = egl_comparison()
    if args.camera_stages:
        import camera_stages  # beside this script

        results["camera_stages"] = camera_stages.measure(seed=args.seed)
        print(camera_stages.table(results["camera_stages"]))
    results["machine"]["load_average_at_the_end"] = os.getloadavg()
    args.json.write_text(json.dumps(results, indent=2) + "\n")
    print(table(results, args.jobs))
    print(f"figures: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
