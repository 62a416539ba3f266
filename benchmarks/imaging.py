"""The real-camera model's cost per stage on a synthetic 320x240 frame pair: lens distortion (remap
from the wider ideal render), exposure blur (averaging the ball's sub-frame patches; the sub-frame
renders themselves are the renderer's cost), the sensor, the shutter's stamp; medians in ms.

    .venv/bin/python benchmarks/imaging.py [--repeat 31] [--number 20] [--cell-seed 1] [--json FILE]

The budget is 3 ms per frame pair for the whole model (docs/cameras.md).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import timeit
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from world_server.cell.as_built import DEFAULT_CELL_SEED, build_cell
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE
from world_server.imaging.distortion import distort_image, lens_remap
from world_server.imaging.exposure import average_subframes, subframe_instants
from world_server.imaging.sensor import SensorConfig, ShotNoise, sensor_image, sensor_rng
from world_server.imaging.shutter import ShutterConfig, draw_clocks, stamp_rng

BUDGET_MS_PER_PAIR = 3.0
# The ball's patch with its smear: ~3 px radius at 5 m, up to ~7 px of smear at 10 ms, a margin.
PATCH_PX = 24
EXPOSURE_S = 0.002


@dataclass(frozen=True)
class Stage:
    """One stage's median cost per frame pair, ms: wall time, and the process's CPU time (less
    sensitive to other processes on a shared machine)."""

    name: str
    ms_per_pair: float
    cpu_ms_per_pair: float
    in_budget: bool  # counted in the per-pair total (the reference variants are not)


def _stage(name: str, func, repeat: int, number: int, in_budget: bool = True) -> Stage:
    func()  # first-call costs (the normal quantile table) are not the steady state's
    wall = timeit.repeat(func, repeat=repeat, number=number)
    cpu = timeit.repeat(func, repeat=repeat, number=number, timer=time.process_time)
    return Stage(name, float(np.median(wall)) / number * 1e3, float(np.median(cpu)) / number * 1e3, in_budget)


def measure(cell_seed: int = DEFAULT_CELL_SEED, repeat: int = 31, number: int = 20) -> tuple[list[Stage], dict]:
    """Time each stage over both cameras of the cell ``cell_seed``; also the one-off costs (ms)."""
    cell = build_cell(cell_seed)
    rng = np.random.default_rng(0)
    t_plan = timeit.default_timer()
    remaps = {cam: lens_remap(cell.K[cam], cell.dist_coeffs[cam], CAMERA_SIZE) for cam in CAMERA_IDS}
    plan_ms = (timeit.default_timer() - t_plan) * 1e3
    renders = {
        cam: rng.integers(0, 256, (r.render_size[1], r.render_size[0], 3), dtype=np.uint8) for cam, r in remaps.items()
    }
    frames = {cam: distort_image(renders[cam], remaps[cam]) for cam in CAMERA_IDS}
    patches = [rng.integers(0, 256, (PATCH_PX, PATCH_PX, 3), dtype=np.uint8) for _ in range(8)]
    sensor, reference = SensorConfig(), SensorConfig(shot_noise=ShotNoise.POISSON)
    clocks = draw_clocks(ShutterConfig(), run_seed=1, cell_seed=1)

    def distortion():
        for cam in CAMERA_IDS:
            distort_image(renders[cam], remaps[cam])

    def blur(count):
        def run():
            for _ in CAMERA_IDS:
                average_subframes(
                    lambda t_s: patches[int(t_s * 1e9) % count], subframe_instants(0.5, EXPOSURE_S, count)
                )

        return run

    def sensing(config):
        def run():
            for index, cam in enumerate(CAMERA_IDS):
                sensor_image(frames[cam], config, EXPOSURE_S, 1.0, sensor_rng(1, 0, index, 7))

        return run

    def stamps():
        for index, cam in enumerate(CAMERA_IDS):
            clocks[cam].host_stamp_s(7, stamp_rng(1, 0, index, 7))

    stages = [
        _stage("distortion (remap)", distortion, repeat, number),
        _stage("exposure blur, 2 sub-frames", blur(2), repeat, number),
        _stage("sensor (Gaussian shot noise)", sensing(sensor), repeat, number),
        _stage("shutter stamp", stamps, repeat, number),
        _stage("exposure blur, 8 sub-frames", blur(8), repeat, number, in_budget=False),
        _stage("sensor (Poisson shot noise)", sensing(reference), repeat, max(number // 4, 1), in_budget=False),
    ]
    render_sizes = {cam: list(r.render_size) for cam, r in remaps.items()}
    return stages, {"lens_remap_plan_ms_both_cameras": plan_ms, "render_size": render_sizes}


def main(cell_seed: int, repeat: int, number: int, json_path: Path | None) -> int:
    """Print the table (and write it as JSON); exit 1 when the wall-time total is over budget."""
    stages, once = measure(cell_seed, repeat, number)
    total = sum(s.ms_per_pair for s in stages if s.in_budget)
    total_cpu = sum(s.cpu_ms_per_pair for s in stages if s.in_budget)
    width = max(len(s.name) for s in stages)
    print(f"{'stage, median per frame pair':<{width}}  {'wall ms':>8}  {'cpu ms':>8}")
    for s in stages:
        note = "" if s.in_budget else "  (not in the total)"
        print(f"{s.name:<{width}}  {s.ms_per_pair:8.3f}  {s.cpu_ms_per_pair:8.3f}{note}")
    print(f"{'total':<{width}}  {total:8.3f}  {total_cpu:8.3f}  (budget {BUDGET_MS_PER_PAIR} ms)")
    print(f"lens_remap, once per run for both cameras: {once['lens_remap_plan_ms_both_cameras']:.0f} ms")
    print(f"ideal renders needed (width, height): {once['render_size']}")
    if json_path is not None:
        report = {
            "stages_ms_per_pair": {s.name: s.ms_per_pair for s in stages},
            "stages_cpu_ms_per_pair": {s.name: s.cpu_ms_per_pair for s in stages},
            "total_ms_per_pair": total,
            "total_cpu_ms_per_pair": total_cpu,
            **once,
        }
        json_path.write_text(json.dumps(report, indent=2) + "\n")
    return 0 if total <= BUDGET_MS_PER_PAIR else 1


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cell-seed", type=int, default=DEFAULT_CELL_SEED)
    parser.add_argument("--repeat", type=int, default=31)
    parser.add_argument("--number", type=int, default=20)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    sys.exit(main(args.cell_seed, args.repeat, args.number, args.json))
