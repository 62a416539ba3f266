"""Free-running shutters: the cameras' true exposure times differ by the drawn phases and drifts, the
stamps carry the drawn delay and jitter, the draws repeat per seed and stay within their ranges."""

import numpy as np
import pytest

from world_server.cell.layout import CAMERA_IDS
from world_server.imaging.shutter import ShutterConfig, draw_clocks, stamp_rng

CONFIG = ShutterConfig()


def test_the_cameras_expose_apart_by_the_drawn_phases():
    clocks = draw_clocks(CONFIG, run_seed=4, cell_seed=1)
    a, b = (clocks[cam] for cam in CAMERA_IDS)
    frames = np.arange(0, 300)
    gap_s = a.exposure_mid_s(frames) - b.exposure_mid_s(frames)
    assert gap_s == pytest.approx(a.phase_s - b.phase_s + frames * (a.period_s - b.period_s), abs=1e-12)
    assert gap_s[0] == a.phase_s - b.phase_s != 0.0
    # Drift: tens of ppm move one camera against the other by microseconds per second.
    assert abs(gap_s[-1] - gap_s[0]) < 300 * CONFIG.drift_ppm_max * 2e-6 / CONFIG.rate_hz


def test_stamps_carry_the_drawn_delay_and_jitter():
    for cam, clock in draw_clocks(CONFIG, run_seed=9, cell_seed=9).items():
        frames = np.arange(20000)
        stamps = clock.host_stamp_s(frames, stamp_rng(9, 0, CAMERA_IDS.index(cam), 0))
        lag = stamps - clock.exposure_mid_s(frames)
        assert lag.mean() == pytest.approx(clock.delay_s, abs=4 * CONFIG.jitter_sigma_s / np.sqrt(frames.size))
        assert lag.std() == pytest.approx(CONFIG.jitter_sigma_s, rel=0.03)
        assert np.all(np.diff(stamps) > 0)  # 1 ms of jitter never reorders 33 ms frames
        one = clock.host_stamp_s(7, stamp_rng(9, 0, 0, 7))
        assert np.shape(one) == () and one == clock.host_stamp_s(7, stamp_rng(9, 0, 0, 7))


def test_draws_repeat_per_seed_stay_in_their_ranges_and_are_uniform():
    def draw(seed, **kw):
        return draw_clocks(CONFIG, run_seed=seed, cell_seed=seed, **kw)

    assert draw(3) == draw(3)
    assert draw(3) != draw(4)
    assert draw(3, camera_ids=["cam3"])["cam3"] == draw(3)["cam3"]
    # The camera's drift and delay are the cell's, the same in every run; the phase is the run's.
    runs = [draw_clocks(CONFIG, run_seed=run, cell_seed=5)["cam2"] for run in (1, 2)]
    assert runs[0].delay_s == runs[1].delay_s and runs[0].drift_ppm == runs[1].drift_ppm
    assert runs[0].phase_s != runs[1].phase_s
    clocks = [c for seed in range(2000) for c in draw(seed).values()]
    nominal = 1 / CONFIG.rate_hz
    phase = np.array([c.phase_s for c in clocks]) / nominal
    drift = np.array([c.drift_ppm for c in clocks])
    delay = np.array([c.delay_s for c in clocks])
    assert phase.min() >= 0 and phase.max() < 1 and phase.mean() == pytest.approx(0.5, abs=0.02)
    assert np.histogram(phase, bins=10, range=(0, 1))[0] == pytest.approx(np.full(10, 400), rel=0.2)
    assert np.abs(drift).max() <= CONFIG.drift_ppm_max and drift.std() == pytest.approx(50 / np.sqrt(3), rel=0.05)
    assert delay.min() >= 0.020 and delay.max() <= 0.060 and delay.mean() == pytest.approx(0.040, abs=0.001)
    for c in clocks[:10]:
        assert c.period_s == pytest.approx(nominal / (1 + c.drift_ppm * 1e-6), rel=1e-15)


def test_frames_between_finds_the_exposures_in_a_window():
    clock = draw_clocks(CONFIG, run_seed=1, cell_seed=1)["cam2"]
    frames = clock.frames_between(0.0, 1.0)
    mids = clock.exposure_mid_s(np.array(frames))
    assert frames.start == 0 and len(frames) == 30 and mids.min() >= 0.0 and mids.max() < 1.0
    t = clock.exposure_mid_s(5)
    assert list(clock.frames_between(t, t + 1e-9)) == [5]
    assert list(clock.frames_between(t - 1e-9, t)) == []
    assert len(clock.frames_between(0.5, 0.2)) == 0


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(rate_hz=0.0), "rate_hz"),
        (dict(drift_ppm_max=-1.0), "drift_ppm_max"),
        (dict(delay_s_range=(0.05, 0.02)), "delay_s_range"),
        (dict(jitter_sigma_s=-0.001), "jitter_sigma_s"),
    ],
)
def test_bad_shutter_settings_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        ShutterConfig(**bad)


def test_an_unknown_camera_is_rejected():
    with pytest.raises(ValueError, match="unknown camera 'cam9'"):
        draw_clocks(CONFIG, run_seed=0, cell_seed=0, camera_ids=["cam9"])
