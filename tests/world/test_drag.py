"""The ball in air: the lab's flight against a tight ODE reference."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from world_server.cell.layout import BALL_RADIUS_M, GRAVITY_M_S2
from world_server.cell.profile import DRAG_CD_SPREAD, CellConfig, Profile
from world_server.cell.throws import EXTENDED_WINDOW, generate_throws, velocity
from world_server.lab import Lab
from world_server.physics.drag import acceleration, drag_k_per_m, draw_drag_k, rk4_step


def _reference(throw, k, t_s):
    """solve_ivp (DOP853, rtol 1e-12) of x'' = g - k |x'| x', sampled at ``t_s``."""

    def rhs(_, y):
        v = y[3:]
        return np.concatenate([v, [0.0, 0.0, -GRAVITY_M_S2] - k * np.linalg.norm(v) * v])

    y0 = np.concatenate([throw.p0, velocity(throw, 0.0)])
    sol = solve_ivp(rhs, (0.0, t_s[-1]), y0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_s)
    return sol.y[:3].T


def test_nominal_k_is_the_issues_value():
    k = drag_k_per_m()
    assert k == pytest.approx(1.2 * 0.47 * math.pi * 0.03**2 / (2 * 0.057))
    assert k == pytest.approx(0.0140, abs=5e-5)
    # ~0.5 m/s^2 at 6 m/s, as the issue says
    assert np.linalg.norm(acceleration([6.0, 0.0, 0.0], k, g=0.0)) == pytest.approx(0.50, abs=0.01)


def test_per_throw_drag_is_seeded_and_within_the_spread():
    ks = np.array([draw_drag_k(3, i) for i in range(400)])
    nominal = drag_k_per_m()
    assert np.all(np.abs(ks / nominal - 1.0) <= DRAG_CD_SPREAD + 1e-12)
    assert ks.min() < 0.9 * nominal and ks.max() > 1.1 * nominal  # it really spreads
    assert draw_drag_k(3, 7) == draw_drag_k(3, 7) and draw_drag_k(3, 7) != draw_drag_k(4, 7)
    assert draw_drag_k(3, 7, spread=0.0) == nominal
    with pytest.raises(ValueError, match=r"drag spread must be in \[0, 1\)"):
        draw_drag_k(0, 0, spread=1.5)


def test_rk4_is_exact_in_vacuum_and_reversible():
    p, v = np.array([0.0, 0.0, 1.0]), np.array([-6.0, 0.5, 2.0])
    p1, v1 = rk4_step(p, v, 0.0, 0.1)
    np.testing.assert_allclose(p1, p + 0.1 * v + [0, 0, -0.5 * GRAVITY_M_S2 * 0.01], atol=1e-15)
    np.testing.assert_allclose(v1, v + [0, 0, -GRAVITY_M_S2 * 0.1], atol=1e-15)
    back = rk4_step(*rk4_step(p, v, 0.014, 1e-3), 0.014, -1e-3)
    np.testing.assert_allclose(back[0], p, atol=1e-12)


@pytest.mark.parametrize("profile_hz", [240, 960])
def test_lab_flight_matches_the_ode_reference_within_half_a_millimetre(profile_hz):
    cell = CellConfig.for_profile(Profile.REAL, gripper=False, physics_hz=profile_hz)
    throws = generate_throws(4, seed=2, window=EXTENDED_WINDOW)
    worst = 0.0
    with Lab(cell) as lab:
        for i, throw in enumerate(throws):
            k = draw_drag_k(1, i)
            lab.release(throw, k)
            positions, t = [], []
            for n in range(1, round(0.9 / lab.dt_s)):
                lab.step()
                if lab.ball_world()[2] <= BALL_RADIUS_M + 0.01:
                    break
                positions.append(lab.ball_world())
                t.append(n * lab.dt_s)
            reference = _reference(throw, k, np.array(t))
            worst = max(worst, float(np.max(np.linalg.norm(np.array(positions) - reference, axis=1))))
            # drag matters: the vacuum path is centimetres away by the end of the flight
            assert np.linalg.norm(positions[-1] - _reference(throw, 0.0, np.array(t[-1:]))[0]) > 0.02
    assert worst <= 5e-4, worst


def test_ghost_keeps_the_contact_free_path_after_the_ball_lands():
    cell = CellConfig.for_profile(Profile.REAL, gripper=False)
    throw = generate_throws(1, seed=5)[0]
    with Lab(cell) as lab:
        lab.release(throw, drag_k_per_m())
        landed = False
        for _ in range(round(1.2 / lab.dt_s)):
            lab.step()
            landed |= not lab.in_free_flight
        assert landed  # the floor took over the ball
        assert lab.ball_world()[2] >= BALL_RADIUS_M - 2e-3  # it did not sink into the floor
        assert lab.ghost_world()[2] < -1.0  # the ghost flew on through it
