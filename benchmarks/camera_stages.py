"""The world's time per camera frame pair by stage with real cameras (render, blur, distortion, sensor)
beside the ideal cameras' render, on seeded throws with the arm still and with it moving every frame
(the still background kept, or rendered afresh per pose); wall and CPU time, as JSON.

    .venv/bin/python benchmarks/camera_stages.py [--throws 3] [--seed 11] [--json FILE]

``benchmarks/throughput.py --camera-stages`` adds the same figures to its own.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from world_server.cell.layout import CAMERA_IDS, CAMERA_RATE_HZ
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import WINDOWS, generate_throws
from world_server.imaging.camera_model import CameraMode, CameraModelConfig
from world_server.lab import Lab
from world_server.real_cameras import STAGES, RealCameras
from world_server.task.episode import Episode

__all__ = ["measure", "main"]

_FRAMES = 15  # per throw: about a flight to the catch plane
_SWAY_RAD = 0.02  # the moving arm's joints sway this much from the ready pose, frame by frame


def _ideal_ms(lab: Lab, moving: bool, cell: CellConfig, throws, seed: int) -> tuple[float, float]:
    wall = cpu = 0.0
    pairs = 0
    for throw_id, throw in enumerate(throws):
        episode = Episode(lab, cell, throw_id, throw, seed)
        for frame in range(_FRAMES):
            if moving:
                lab.set_joints(np.asarray(cell.home_q_rad) + _SWAY_RAD * np.sin(frame + np.arange(6)))
            w0, c0 = time.perf_counter(), time.process_time()
            for cam in CAMERA_IDS:
                lab.render(cam)
            wall, cpu, pairs = wall + time.perf_counter() - w0, cpu + time.process_time() - c0, pairs + 1
            for _ in range(cell.steps_per_frame):
                episode.step()
    return 1e3 * wall / pairs, 1e3 * cpu / pairs


def _real_ms(lab: Lab, moving: bool, cell: CellConfig, throws, seed: int) -> dict:
    rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL), seed)
    for throw_id, throw in enumerate(throws):
        episode = Episode(lab, cell, throw_id, throw, seed)
        rig.throw_started(throw_id, throw, episode.drag_k_per_m)
        for frame in range(_FRAMES):
            if moving:
                lab.set_joints(np.asarray(cell.home_q_rad) + _SWAY_RAD * np.sin(frame + np.arange(6)))
            for cam in CAMERA_IDS:
                rig.render(cam, frame, frame / CAMERA_RATE_HZ)
            for _ in range(cell.steps_per_frame):
                episode.step()
    per_pair = len(CAMERA_IDS)
    wall, cpu = rig.stage_ms_per_frame(), rig.stage_ms_per_frame(cpu=True)
    return {
        "wall_ms": {s: per_pair * wall[s] for s in STAGES},
        "cpu_ms": {s: per_pair * cpu[s] for s in STAGES},
        "model_cpu_ms": per_pair * (cpu["blur"] + cpu["distortion"] + cpu["sensor"]),
        "background_cache": rig.cache_stats(),
    }


def measure(throws: int = 3, seed: int = 11) -> dict:
    """Per frame pair, ms: the ideal render and each real stage, arm still and moving."""
    cell = CellConfig.for_profile(Profile.REAL)
    listed = generate_throws(throws, seed, WINDOWS[cell.window])
    out = {}
    for arm in ("still", "moving"):
        with Lab(cell) as lab:
            ideal_wall, ideal_cpu = _ideal_ms(lab, arm == "moving", cell, listed, seed)
        with Lab(cell) as lab:
            real = _real_ms(lab, arm == "moving", cell, listed, seed)
        out[arm] = {"ideal_render_wall_ms": ideal_wall, "ideal_render_cpu_ms": ideal_cpu, "real": real}
    return out


def table(figures: dict) -> str:
    lines = ["per frame pair [ms]      " + "  ".join(f"{s:>16}" for s in ("ideal render", *STAGES))]
    for arm, f in figures.items():
        for clock in ("wall", "cpu"):
            real = f["real"][f"{clock}_ms"]
            cells = [f[f"ideal_render_{clock}_ms"], *(real[s] for s in STAGES)]
            lines.append(f"arm {arm:6} {clock:4}         " + "  ".join(f"{v:16.2f}" for v in cells))
        lines.append(f"arm {arm:6} imaging model (blur + distortion + sensor), CPU: {f['real']['model_cpu_ms']:.2f}")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--throws", type=int, default=3)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--json", type=Path, default=Path("camera_stages.json"), metavar="FILE")
    args = parser.parse_args()
    figures = measure(args.throws, args.seed)
    args.json.write_text(json.dumps(figures, indent=2) + "\n")
    print(table(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
