"""World server and vision controller as two OS processes over Zenoh on loopback."""

import tempfile

import numpy as np
import pytest

from harness import RunFailed, RunSettings, run_loopback
from vision_controller.config import Estimator
from world_server.cell.profile import Profile

pytestmark = pytest.mark.slow  # every test here starts the real processes


def test_catches_at_least_19_of_20_seeded_throws(tmp_path):
    result = run_loopback(RunSettings(throws=20, seed=7, profile=Profile.THESIS, log_dir=tmp_path))
    throws = result.finished
    assert len(throws) == 20
    assert sum(t.caught for t in throws) >= 19, [(t.throw_id, t.miss_m) for t in throws]
    errors = [t.final_prediction_error_m for t in throws]
    assert np.median(errors) <= 5e-3
    for record in throws:
        assert [c.frame for c in record.commands] == list(range(record.end.frames))  # every pair answered


def test_a_seeded_lockstep_run_is_reproducible_bit_for_bit(tmp_path):
    runs = [
        run_loopback(RunSettings(throws=3, seed=11, profile=Profile.THESIS, log_dir=tmp_path / str(i)))
        for i in range(2)
    ]
    for a, b in zip(*(r.finished for r in runs)):
        assert a.end == b.end
        assert a.commands == b.commands
        assert len(a.traces) == len(b.traces) > 0
        for ta, tb in zip(a.traces, b.traces):  # all but the stage timings, which are wall time
            for name in ("frame", "samples", "status", "uv_cam2", "uv_cam3", "p_world", "estimate", "grasp_world"):
                va, vb = getattr(ta, name), getattr(tb, name)
                assert (va is None and vb is None) or np.array_equal(va, vb), name


def test_the_rays_estimator_catches_too(tmp_path):
    result = run_loopback(
        RunSettings(throws=6, seed=9, profile=Profile.THESIS, log_dir=tmp_path, estimator=Estimator.RAYS)
    )
    assert all(t.caught for t in result.finished)
    assert all(t.final_prediction_error_m < 5e-3 for t in result.finished)


def test_a_run_without_a_log_folder_leaves_none_behind_unless_it_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    run_loopback(RunSettings(throws=1, seed=2, profile=Profile.THESIS))
    assert list(tmp_path.iterdir()) == []
    # A controller refusing its options exits at once: the run fails and keeps the logs, saying where.
    refused = RunSettings(throws=1, seed=2, profile=Profile.THESIS, controller_args=("--ready-pose", "1,2"))
    with pytest.raises(RunFailed, match=r"vision controller exited(.|\n)*the processes' logs: .*catchlab-") as failed:
        run_loopback(refused)
    (kept,) = tmp_path.iterdir()
    assert str(kept) in str(failed.value) and "--ready-pose" in (kept / "controller.log").read_text()
