"""Shared by the Rerun view tests (test_view_*.py): a quiet HOME for every test, and reading an
.rrd file back through Rerun's own API and command line.

Every test runs with HOME and the XDG directories in a temporary folder and without ``CI`` in
the environment, so the view's own analytics switch is what keeps Rerun quiet: no test may
leave an analytics directory behind (Rerun creates one as soon as its pipeline starts).
``quiet_home`` is that autouse fixture: each module that imports it runs every test under it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from scipy.spatial.transform import Rotation

import protocol
from harness.mcap import read_messages
from harness.view.output import ANALYTICS_OFF

__all__ = [
    "_analytics_dirs",
    "_chunks",
    "_column",
    "_quiet_env",
    "_recorded",
    "_rows",
    "_rrd",
    "_transforms",
    "quiet_home",
]

RERUN = str(Path(sys.executable).with_name("rerun"))


def _quiet_env(home: Path) -> dict[str, str]:
    """The environment of a process the tests start: its own HOME, no CI (the view must set it)."""
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env.update(HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"), XDG_DATA_HOME=str(home / ".local/share"))
    return env


def _analytics_dirs(home: Path) -> list[Path]:
    return sorted(home.rglob("analytics*"))


@pytest.fixture(autouse=True)
def quiet_home(tmp_path, monkeypatch):
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.delenv("CI", raising=False)  # the view must switch analytics off itself
    for name, value in _quiet_env(home).items():
        monkeypatch.setenv(name, value)
    yield home
    assert _analytics_dirs(home) == [], "Rerun started its analytics pipeline"


def _recorded(path: Path) -> list[protocol.Message]:
    with read_messages(path) as stream:
        return [r.message for r in stream]


def _chunks(path: Path):
    return list(rr.chunk.RrdReader(path).stream())


def _rows(path: Path) -> Counter:
    """Non-empty rows per (entity, component) of a recording's data."""
    rows: Counter = Counter()
    for chunk in _chunks(path):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                column = batch.column(name)
                rows[(chunk.entity_path, name)] += len(column) - column.null_count
    return rows


def _column(path: Path, entity: str, component: str) -> list[tuple[float, object]]:
    """``(run_time in s, batch)`` of every row of ``component`` at ``entity``, in time order."""
    values = []
    for chunk in _chunks(path):
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        times = batch.column("run_time").cast("int64").to_pylist()
        for t_ns, value in zip(times, batch.column(component).to_pylist()):
            if value is not None:
                values.append((t_ns / 1e9, value))
    return sorted(values, key=lambda tv: tv[0])


def _rrd(*args: str) -> subprocess.CompletedProcess:
    """Rerun's command line; it too starts the analytics pipeline unless told not to."""
    env = {**os.environ, **ANALYTICS_OFF}
    return subprocess.run([RERUN, "rrd", *args], capture_output=True, text=True, timeout=120, env=env)


def _transforms(batch, keep_order: bool = False):
    """child frame -> (parent frame, 4x4) of the Transform3D rows of one record batch."""
    names = batch.schema.names
    rows = []
    for i in range(batch.num_rows):
        row = {n: batch.column(n)[i].as_py() for n in names if n.startswith("Transform3D:")}
        if not row.get("Transform3D:child_frame"):
            continue
        for j, child in enumerate(row["Transform3D:child_frame"]):
            T = np.eye(4)
            if row.get("Transform3D:translation"):
                T[:3, 3] = row["Transform3D:translation"][j]
            if row.get("Transform3D:quaternion"):
                T[:3, :3] = Rotation.from_quat(row["Transform3D:quaternion"][j]).as_matrix()
            if row.get("Transform3D:mat3x3"):
                T[:3, :3] = np.reshape(row["Transform3D:mat3x3"][j], (3, 3), order="F")
            rows.append((child, (row["Transform3D:parent_frame"][j], T)))
    return rows if keep_order else dict(rows)
