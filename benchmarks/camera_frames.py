"""One camera frame of each camera mode, ideal and real, as PNGs (docs/figures/camera_{ideal,real}.png):
the same throw, frame and camera, the real frame through the cell as built, the clutter, blur, lens
and sensor.

    .venv/bin/python benchmarks/camera_frames.py [--out docs/figures] [--frame 10] [--camera cam2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from world_server.cell.layout import CAMERA_RATE_HZ
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import WINDOWS, generate_throws
from world_server.imaging.camera_model import CameraMode, CameraModelConfig
from world_server.lab import Lab
from world_server.real_cameras import RealCameras
from world_server.task.episode import Episode


def _frame(real: bool, camera: str, frame: int, seed: int):
    cell = CellConfig.for_profile(Profile.REAL)
    throw = generate_throws(1, seed, WINDOWS[cell.window])[0]
    with Lab(cell) as lab:
        rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL), seed) if real else None
        episode = Episode(lab, cell, 0, throw, seed)
        if rig is not None:
            rig.throw_started(0, throw, episode.drag_k_per_m)
        for _ in range(frame * cell.steps_per_frame):
            episode.step()
        return rig.render(camera, frame, frame / CAMERA_RATE_HZ).pixels if rig else lab.render(camera)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    parser.add_argument("--frame", type=int, default=10)
    parser.add_argument("--camera", default="cam2")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    for mode in ("ideal", "real"):
        pixels = _frame(mode == "real", args.camera, args.frame, args.seed)
        path = args.out / f"camera_{mode}.png"
        cv2.imwrite(str(path), cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(path, path.stat().st_size, "bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
