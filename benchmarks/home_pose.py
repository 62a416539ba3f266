"""Where the real cell's arm should wait for a throw: the home pose of a catch window, derived.

    .venv/bin/python benchmarks/home_pose.py [--window extended] [--throws 200] [--seed 1]

For each seeded throw of the window, with its true flight (drag coefficient included) and the arm
at rest in a start pose, the catcher's own candidates (``vision_controller.planning.interception``) give
the catch the arm reaches with the most time to spare, when its first command takes effect one
frame plus the real cell's latency after release. The home pose is the median, joint by joint,
of those catches' joints from the thesis's ready pose; the script prints it and how many throws
have a catch the arm reaches in time from either pose. ``world_server.cell.profile.HOME_Q_DEG`` holds
the extended window's, rounded to 0.1 deg (seed 1, 200 throws: 47 of 200 from the ready pose,
111 from the home pose; the live catcher catches more than either count, as it may meet the ball
still moving).
"""

from __future__ import annotations

import argparse

import numpy as np

from vision_controller.arm.motion import CommandedMotion
from vision_controller.config import READY_Q_DEG
from vision_controller.estimation.drag_fit import DragEstimate
from vision_controller.planning.interception import InterceptConfig, candidate_table
from world_server.cell.layout import CAMERA_RATE_HZ
from world_server.cell.profile import REAL_LATENCY_S, CellConfig, Profile
from world_server.cell.throws import WINDOWS, Throw, Window, generate_throws, velocity
from world_server.physics.drag import draw_drag_k

T_EFFECT_S = 1.0 / CAMERA_RATE_HZ + REAL_LATENCY_S  # the first command answers frame 1


def best_catch(throw: Throw, k_per_m: float, q_start_rad: np.ndarray, config: InterceptConfig):
    """(slack s, joints rad) of the catch of ``throw`` the arm at rest at ``q_start_rad`` meets
    with the most time to spare (negative: late), or None if no candidate is reachable."""
    state = np.r_[throw.p0, velocity(throw), k_per_m]
    # The true flight as an estimate that is sure of itself (the fit's other fields play no part).
    truth = DragEstimate(0.0, state, 1e-12 * np.eye(7), sigma_px=0.2, inliers=np.ones(8, bool), residual_rms_px=0.1)
    flight = truth.flight(T_EFFECT_S + 1.2)
    best = None
    motion = CommandedMotion(q_start_rad)
    table = candidate_table(truth, flight, motion=motion, t_effect_s=T_EFFECT_S, q_near=q_start_rad, config=config)
    for c in (table.row(n) for n in range(len(table))):
        if c.reachable and c.acceptable(config.angle_limit_rad):
            slack = c.t_catch_s - T_EFFECT_S - c.duration_s
            if best is None or slack > best[0]:
                best = (slack, c.q)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--window", type=Window, choices=list(Window), default=Window.EXTENDED)
    parser.add_argument("--throws", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    cell = CellConfig.for_profile(Profile.REAL, window=args.window)
    throws = generate_throws(args.throws, args.seed, WINDOWS[args.window])
    ks = [draw_drag_k(args.seed, i, cell.drag_spread) for i in range(len(throws))]
    config = InterceptConfig()

    def on_time(q_start_rad: np.ndarray) -> tuple[int, list]:
        bests = [best_catch(throw, k, q_start_rad, config) for throw, k in zip(throws, ks)]
        return sum(b is not None and b[0] >= 0.0 for b in bests), bests

    ready = np.deg2rad(READY_Q_DEG)
    from_ready, bests = on_time(ready)
    home_deg = np.round(np.rad2deg(np.median([b[1] for b in bests if b is not None], axis=0)), 1)
    from_home, _ = on_time(np.deg2rad(home_deg))
    print(f"{args.window.value} window, {len(throws)} throws (seed {args.seed}):")
    print(f"  ready pose {READY_Q_DEG.tolist()} deg: {from_ready} reach a catch in time")
    print(f"  home pose  {home_deg.tolist()} deg: {from_home} reach a catch in time")
    print(f"  the cell's home for this window: {cell.home_q_deg.tolist()} deg")


if __name__ == "__main__":
    main()
