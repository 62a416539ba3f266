"""The world server's camera options (``--cameras ideal|real`` and each real part's switch), turned
into a ``CameraModelConfig``; a bad value is a ValueError naming the option."""

from __future__ import annotations

import argparse
import dataclasses

from world_server.imaging.camera_model import CameraMode, CameraModelConfig, ShutterMode

__all__ = ["PART_OPTIONS", "add_camera_arguments", "cameras_from_args"]

_SWITCH = {"on": True, "off": False}
# option -> (CameraModelConfig field, choices); the choices' values are the field's.
PART_OPTIONS: dict[str, tuple[str, dict]] = {
    "--sensor": ("sensor", _SWITCH),
    "--blur": ("blur", _SWITCH),
    "--distortion": ("distortion", _SWITCH),
    "--shutters": ("shutters", {m.value: m for m in ShutterMode}),
    "--cell-as-built": ("cell_as_built", _SWITCH),
    "--distractors": ("distractors", _SWITCH),
}
_HELP = {
    "sensor": "the EMVA 1288 sensor: Bayer mosaic, shot and dark noise, 8-bit quantisation",
    "blur": "the ball's exposure blur (sub-frame renders averaged)",
    "distortion": "the lens's Brown-Conrady distortion",
    "shutters": "free: each camera's own phase, drift, delay and stamp jitter; synced: both at the tick",
    "cell_as_built": "cameras and robot base where the build put them (--cell-seed), not the drawing's",
    "distractors": "textured floor and walls, a bench with a green object, a swinging cable",
}


def _dest(option: str) -> str:
    return option.lstrip("-").replace("-", "_")


def add_camera_arguments(parser: argparse.ArgumentParser) -> None:
    """The camera options, in a group of their own."""
    group = parser.add_argument_group("cameras (docs/cameras.md): --cameras real turns every part below on")
    default = CameraModelConfig()
    group.add_argument(
        "--cameras",
        choices=[m.value for m in CameraMode],
        default=default.mode.value,
        help="ideal: pinholes told exactly to the controller; real: sensor, blur, lens, free-running "
        f"shutters, the cell as built, clutter (default: {default.mode.value})",
    )
    for option, (name, choices) in PART_OPTIONS.items():
        shown = {v: k for k, v in choices.items()}[getattr(default, name)]
        group.add_argument(option, choices=list(choices), help=f"{_HELP[name]} (real: {shown})")
    group.add_argument(
        "--cell-seed", type=int, metavar="N", help=f"which build of the cell (default: {default.cell_seed})"
    )
    group.add_argument(
        "--exposure-ms",
        type=float,
        metavar="MS",
        help=f"each frame's exposure (default: {1e3 * default.exposure_s:g})",
    )


def cameras_from_args(args: argparse.Namespace) -> CameraModelConfig:
    """The camera model the options ask for; ValueError if a part is set without ``--cameras real``
    or a value is out of range."""
    mode = CameraMode(args.cameras)
    overrides = {}
    for option, (name, choices) in PART_OPTIONS.items():
        if (value := getattr(args, _dest(option))) is not None:
            overrides[option] = (name, choices[value])
    if args.cell_seed is not None:
        overrides["--cell-seed"] = ("cell_seed", args.cell_seed)
    if args.exposure_ms is not None:
        overrides["--exposure-ms"] = ("exposure_s", args.exposure_ms / 1e3)
    if overrides and mode is not CameraMode.REAL:
        raise ValueError(f"{next(iter(overrides))} needs --cameras real")
    if mode is CameraMode.REAL and getattr(args, "centroid_noise", 0.0):
        raise ValueError("--centroid-noise shifts an ideal camera's ball; with --cameras real it is not used")
    for option, (name, value) in overrides.items():
        try:
            dataclasses.replace(CameraModelConfig(mode=mode), **{name: value})
        except ValueError as exc:
            raise ValueError(f"{option}: {exc}") from None
    return dataclasses.replace(CameraModelConfig(mode=mode), **dict(overrides.values()))
