"""Run the thesis's catch pipeline (``CatchPlanner``) on one simulated throw, without Zenoh.

The world's ``Lab`` renders the two camera frames of the ball on its true flight (thesis eq. 1-3)
every 1/30 s; the planner takes each pair and says what it would command. At the end the predicted
crossing of the catch plane is set beside the true one.

    .venv/bin/python examples/01_planner_offline.py
"""

import numpy as np

from protocol.conventions import CAMERA_IDS, CAMERA_RATE_HZ, projection
from vision_controller.pipeline import CatchPlanner, StereoRig
from world_server.cell.throws import crossing, generate_throws, position
from world_server.lab import Lab


def main(seed: int = 4, frames: int = 12) -> None:
    throw = generate_throws(1, seed=seed)[0]  # a standard-window throw of the thesis's kind
    t_P, p_P = crossing(throw)
    with Lab() as lab:  # the thesis's lab: no drag, so the ball flies eq. 1-3 exactly
        cameras = [lab.cameras[cam] for cam in CAMERA_IDS]
        rig = StereoRig(*CAMERA_IDS, *(projection(c.K, c.T_world_camera) for c in cameras))
        planner = CatchPlanner(rig)  # the thesis's estimator and plane planner
        for k in range(frames):
            t_s = k / CAMERA_RATE_HZ
            lab.place_ball(position(throw, t_s))
            decision = planner.step(t_s, {cam: lab.render(cam) for cam in CAMERA_IDS})
            q = ", ".join(f"{v:6.1f}" for v in decision.q_deg)
            print(
                f"frame {k:2d}  t={t_s:.3f} s  samples {decision.samples:2d}  {decision.status.value:20s}  q=[{q}] deg"
            )
    if decision.crossing is None:
        raise SystemExit("no prediction after the frames given")
    error_mm = 1e3 * np.linalg.norm(decision.crossing.point - p_P)
    print(f"true crossing      t_P={t_P:.3f} s at ({p_P[0]:.3f}, {p_P[1]:.3f}, {p_P[2]:.3f}) m")
    c = decision.crossing
    print(f"predicted crossing t_P={c.t_P:.3f} s at ({c.X_P:.3f}, {c.Y_P:.3f}, {c.Z_P:.3f}) m")
    print(f"prediction error {error_mm:.1f} mm")


if __name__ == "__main__":
    main()
