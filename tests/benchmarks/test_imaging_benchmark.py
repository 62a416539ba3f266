"""The imaging benchmark (benchmarks/imaging.py) runs and reports every stage; no timing asserted."""

from __future__ import annotations

import json

from conftest import load_benchmark


def _load():
    return load_benchmark("imaging", "imaging_benchmark")


def test_the_benchmark_times_every_stage_and_writes_its_json(tmp_path, capsys):
    bench = _load()
    out = tmp_path / "imaging.json"
    bench.main(cell_seed=1, repeat=1, number=1, json_path=out)
    report = json.loads(out.read_text())
    stages = set(report["stages_ms_per_pair"])
    assert {"distortion (remap)", "sensor (Gaussian shot noise)", "exposure blur, 2 sub-frames"} <= stages
    assert all(ms > 0 for ms in report["stages_ms_per_pair"].values())
    assert set(report["render_size"]) == {"cam2", "cam3"}
    assert "total" in capsys.readouterr().out
