"""The lab's clutter as data: textures repeat per cell seed and are never green, the green object,
the bench and the swinging cable are in the cameras' view, the cable swings as a pendulum, and each
throw's lighting is drawn within its spread."""

import math

import numpy as np
import pytest

from protocol.conventions import projection
from world_server.cell.clutter import (
    BENCH,
    CABLE,
    GREEN_OBJECT,
    SURFACES,
    LightingConfig,
    TextureKind,
    cable_for_throw,
    texture,
    throw_lighting,
)
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_SIZE, T_WORLD_CAMERA


def _in_view(p_world) -> list[str]:
    """The cameras whose image holds the point."""
    seen = []
    for cam in CAMERA_IDS:
        h = projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) @ np.append(p_world, 1.0)
        u, v = h[:2] / h[2]
        if h[2] > 0 and 0 <= u < CAMERA_SIZE[0] and 0 <= v < CAMERA_SIZE[1]:
            seen.append(cam)
    return seen


@pytest.mark.parametrize("kind", list(TextureKind))
def test_textures_repeat_per_cell_seed_and_are_grey_not_green(kind):
    image = texture(kind, 3)
    assert image.shape == (512, 512, 3) and image.dtype == np.uint8
    assert np.array_equal(image, texture(kind, 3))
    assert not np.array_equal(image, texture(kind, 4))
    rgb = image.astype(int)
    assert (rgb[..., 1] <= rgb[..., 0]).all() and (rgb[..., 1] >= rgb[..., 2]).all()
    assert rgb.std() > 5  # textured, not flat
    assert texture(kind, 3, (64, 32)).shape == (32, 64, 3)


def test_the_two_textures_differ():
    assert abs(texture(TextureKind.CONCRETE, 1).mean() - texture(TextureKind.PLASTER, 1).mean()) > 50


def test_the_green_object_stands_on_the_bench_in_view():
    bench_top = BENCH.center_m[2] + BENCH.half_extents_m[2]
    assert GREEN_OBJECT.center_m[2] - GREEN_OBJECT.height_m / 2 == pytest.approx(bench_top)
    assert np.all(np.abs(np.subtract(GREEN_OBJECT.center_m[:2], BENCH.center_m[:2])) < BENCH.half_extents_m[:2])
    assert _in_view(GREEN_OBJECT.center_m) and _in_view(BENCH.center_m)
    rgba = GREEN_OBJECT.rgba
    assert rgba[1] > 0.8 and rgba[0] < 0.1 and rgba[2] < 0.2  # the ball's green, near enough
    assert SURFACES[0].kind is TextureKind.CONCRETE and {s.kind for s in SURFACES[1:]} == {TextureKind.PLASTER}


def test_the_cable_is_in_view_during_every_throw():
    for throw_id in range(40):
        cable = cable_for_throw(7, throw_id)
        for t_s in np.arange(0.0, 1.0, 1 / 30):
            assert _in_view(cable.end_at(t_s)), (throw_id, t_s)


def test_the_cable_swings_as_a_pendulum():
    cable = cable_for_throw(2, 5)
    assert cable.period_s == pytest.approx(2 * math.pi * math.sqrt(1.6 / 9.82))
    pivot = np.array(cable.pivot_m)
    for t_s in np.linspace(0.0, 5.0, 41):
        end = cable.end_at(t_s)
        assert np.linalg.norm(end - pivot) == pytest.approx(cable.length_m)
        assert cable.angle_rad(t_s + cable.period_s) == pytest.approx(cable.angle_rad(t_s), abs=1e-12)
        assert abs(cable.angle_rad(t_s)) <= cable.amplitude_rad
        centre, q_xyzw = cable.pose_at(t_s)
        assert centre == pytest.approx((pivot + end) / 2)
        # The cylinder's local z, rotated by q, runs along the cable.
        x, y, z, w = q_xyzw
        local_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        assert np.linalg.norm(q_xyzw) == pytest.approx(1.0)
        assert local_z == pytest.approx((pivot - end) / cable.length_m, abs=1e-12)
    assert cable_for_throw(2, 5) == cable and cable_for_throw(2, 6) != cable
    phases = np.array([cable_for_throw(1, i).phase_rad for i in range(3000)])
    assert phases.min() >= 0 and phases.max() < 2 * math.pi and phases.mean() == pytest.approx(math.pi, rel=0.03)
    assert CABLE.phase_rad == 0.0


def test_each_throws_lighting_is_drawn_within_its_spread():
    config = LightingConfig()
    a = throw_lighting(config, 1, 4)
    assert a.level == throw_lighting(config, 1, 4).level and a.level != throw_lighting(config, 1, 5).level
    draws = [throw_lighting(config, 1, i) for i in range(4000)]
    levels = np.array([d.level for d in draws])
    directions = np.array([d.direction_world for d in draws])
    assert levels.min() >= 0.7 and levels.max() <= 1.3 and levels.std() == pytest.approx(0.3 / math.sqrt(3), rel=0.05)
    assert np.linalg.norm(directions, axis=1) == pytest.approx(np.ones(len(draws)))
    assert np.rad2deg(np.arccos(directions[:, 2])).max() <= 30.0
    # Uniform over the cap: the cosine of the tilt is uniform between cos(30 deg) and 1.
    assert directions[:, 2].mean() == pytest.approx((1 + math.cos(math.radians(30))) / 2, abs=0.002)


@pytest.mark.parametrize(
    "bad, match",
    [(dict(level_spread=1.0), "level_spread"), (dict(direction_spread_rad=-0.1), "direction_spread_rad")],
)
def test_bad_lighting_settings_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        LightingConfig(**bad)


def test_a_tiny_texture_is_rejected():
    with pytest.raises(ValueError, match="at least 16x16"):
        texture(TextureKind.PLASTER, 0, (8, 64))
