import json
import math

import numpy as np
import pytest

from world_server.cell.layout import CATCH_PLANE_X_M
from world_server.cell.throws import (
    EXTENDED_WINDOW,
    STANDARD_WINDOW,
    Throw,
    crossing,
    generate_throws,
    load_throws,
    position,
    seen_whole,
)


def test_generated_throws_cross_the_standard_window():
    throws = generate_throws(500, seed=3)
    for throw in throws:
        assert np.all(np.abs(throw.p0 - [0, 0, 1]) <= 0.05)
        t_P, p = crossing(throw)
        assert 0.5 <= t_P <= 0.6
        assert p[0] == pytest.approx(CATCH_PLANE_X_M, abs=1e-12)
        assert -0.35 <= p[1] <= 0.15 and 0.6 <= p[2] <= 1.0


def test_generator_is_seeded():
    assert generate_throws(5, seed=7) == generate_throws(5, seed=7)
    assert generate_throws(5, seed=7) != generate_throws(5, seed=8)


def test_position_is_thesis_eq_1_to_3():
    throw = Throw(0.01, -0.02, 1.03, 6.1, math.radians(21.0), math.radians(93.0))
    t = 0.37
    c, g = math.cos(throw.theta), 9.82
    expected = [
        -throw.v0 * c * math.sin(throw.phi) * t + throw.x0,
        -throw.v0 * c * math.cos(throw.phi) * t + throw.y0,
        throw.v0 * math.sin(throw.theta) * t - 0.5 * g * t * t + throw.z0,
    ]
    np.testing.assert_allclose(position(throw, t), expected, atol=1e-15)


def test_throw_moving_away_never_crosses():
    assert crossing(Throw(0, 0, 1, 5.0, 0.2, -math.pi / 2)) is None


def test_throws_file_round_trip(tmp_path):
    throws = generate_throws(4, seed=1)
    path = tmp_path / "throws.json"
    path.write_text(json.dumps([t.as_degrees_dict() for t in throws]))
    loaded = load_throws(path)
    for a, b in zip(throws, loaded):
        np.testing.assert_allclose(
            [a.x0, a.y0, a.z0, a.v0, a.theta, a.phi], [b.x0, b.y0, b.z0, b.v0, b.theta, b.phi], rtol=1e-15, atol=1e-15
        )


@pytest.mark.parametrize(
    "content, match",
    [
        ("{", "not JSON"),
        ('{"x0": 1}', "expected a JSON list"),
        ("[3]", "throw 0: expected an object"),
        ('[{"x0": 0, "y0": 0, "z0": 1, "v0": 6}]', "missing theta_deg, phi_deg"),
        ('[{"x0": 0, "y0": 0, "z0": 1, "v0": 6, "theta_deg": 20, "phi_deg": 90, "w": 1}]', "unknown keys w"),
        ('[{"x0": "a", "y0": 0, "z0": 1, "v0": 6, "theta_deg": 20, "phi_deg": 90}]', "x0 must be a finite number"),
        ('[{"x0": 0, "y0": 0, "z0": 1, "v0": NaN, "theta_deg": 20, "phi_deg": 90}]', "v0 must be a finite number"),
        ('[{"x0": 0, "y0": 0, "z0": 1, "v0": -1, "theta_deg": 20, "phi_deg": 90}]', "v0 must be > 0"),
    ],
)
def test_bad_throws_files_are_rejected_with_the_reason(tmp_path, content, match):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=match):
        load_throws(path)


def test_missing_throws_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read throws file"):
        load_throws(tmp_path / "absent.json")


def test_window_defaults_are_the_standard_catch_window():
    assert STANDARD_WINDOW.y_m == (-0.35, 0.15) and STANDARD_WINDOW.z_m == (0.6, 1.0)
    assert STANDARD_WINDOW.flight_s == (0.5, 0.6)


def test_extended_window_throws_cross_its_larger_area_and_stay_in_both_views():
    throws = generate_throws(300, seed=4, window=EXTENDED_WINDOW)
    assert generate_throws(5, seed=4, window=EXTENDED_WINDOW) == throws[:5]
    for throw in throws:
        assert np.linalg.norm(throw.p0 - [0, 0, 1]) <= 0.1
        t_P, p = crossing(throw)
        assert 0.45 <= t_P <= 0.8
        assert -0.8 <= p[1] <= 0.3 and 0.3 <= p[2] <= 1.4
        assert seen_whole(throw, 12)
    t_P = np.array([crossing(t)[0] for t in throws])
    y = np.array([crossing(t)[1][1] for t in throws])
    assert t_P.max() > 0.7 and y.min() < -0.7 and y.max() > 0.25  # it fills the window


def test_seen_whole_rejects_a_throw_that_leaves_a_view():
    inside = generate_throws(1, seed=0)[0]
    assert seen_whole(inside, 12)
    wide = Throw(0.0, 0.0, 1.0, 6.0, math.radians(10.0), math.radians(60.0))  # far to the side
    assert seen_whole(wide, 3) and not seen_whole(wide, 12)


def test_seen_whole_agrees_with_the_rendered_frames():
    from vision_controller.perception.color import detect_ball
    from world_server.cell.layout import BALL_RADIUS_M, CAMERA_RATE_HZ
    from world_server.lab import Lab

    with Lab() as lab:
        for throw in generate_throws(3, seed=9, window=EXTENDED_WINDOW):
            for k in (0, 6, 11):
                p = position(throw, k / CAMERA_RATE_HZ)
                lab.place_ball(p)
                for cam, camera in lab.cameras.items():
                    detection = detect_ball(lab.render(cam))
                    assert detection is not None
                    assert np.linalg.norm(detection.uv - camera.project(p)) < 1.0
                    # the whole disc: as many green pixels as a full ball at that depth covers
                    r_px = np.sqrt(camera.K[0, 0] * camera.K[1, 1]) * BALL_RADIUS_M / camera.depth(p)
                    assert detection.pixels == pytest.approx(np.pi * r_px**2, rel=0.3)
