"""Every bad command-line value is a one-line error and exit code 2, before any session opens."""

import re

import pytest
import zenoh

from vision_controller.__main__ import cli as controller_cli
from world_server.__main__ import cli as world_cli

THROW = '{"x0": %s, "y0": 0, "z0": 1, "v0": %s, "theta_deg": 20, "phi_deg": 180}'


@pytest.fixture(autouse=True)
def no_session(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a session was opened")

    monkeypatch.setattr(zenoh, "open", refuse)


def exit_code(cli, argv) -> int:
    try:
        return cli(argv)
    except SystemExit as e:  # argparse's own errors exit from inside parse_args
        return e.code


def one_line_error(capsys, prog: str) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{prog}: "), err
    return err


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--world", "a/b"], r"world id: 'a/b' is not one Zenoh key chunk"),
        (["--world", "a b"], r"world id: 'a b' is not one Zenoh key chunk"),
        (["--log-level", "bogus"], r"argument --log-level: invalid choice: 'BOGUS'"),
        (["--noise-seed", "-1"], r"--noise-seed must be >= 0, got -1"),
        (["--seed", "-1"], r"--seed must be >= 0, got -1"),
        (["--throws", "-2"], r"--throws must be >= 0, got -2"),
        (["--throws", "many"], r"argument --throws: invalid int value: 'many'"),
        (["--command-timeout", "-1"], r"command_timeout_s must be a finite number > 0, got -1.0"),
        (["--command-timeout", "inf"], r"command_timeout_s must be a finite number > 0, got inf"),
        (["--controller-timeout", "nan"], r"controller_timeout_s must be a finite number > 0, got nan"),
        (["--pixel-noise", "nan"], r"noise pixel_sigma must be finite, got nan"),
        (["--centroid-noise", "nan"], r"noise centroid_sigma_px must be finite, got nan"),
        (["--centroid-noise", "-1"], r"noise standard deviations must be >= 0"),
        (["--drop-frames", "nan"], r"drop probability must be in \[0, 1\)"),
        (["--mode", "bogus"], r"argument --mode: invalid choice"),
    ],
)
def test_world_server_rejects(argv, match, capsys):
    assert exit_code(world_cli, argv) == 2
    assert re.search(match, one_line_error(capsys, "world-server"))


@pytest.mark.parametrize(
    "x0, v0, match",
    [
        ("1" + "0" * 400, "8", r"throw 0: x0 must be a finite number, got 1000"),
        ("0", "1e300", r"throw 0: v0 must be within \+-100, got 1e\+300"),
        ("0", "-1e400", r"throw 0: v0 must be a finite number"),
    ],
)
def test_world_server_rejects_throws_files(tmp_path, x0, v0, match, capsys):
    path = tmp_path / "throws.json"
    path.write_text(f"[{THROW % (x0, v0)}]")
    assert exit_code(world_cli, ["--throws-file", str(path)]) == 2
    assert re.search(match, one_line_error(capsys, "world-server"))


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--world", "a b"], r"world id: 'a b' is not one Zenoh key chunk"),
        (["--world", "a/b"], r"world id: 'a/b' is not one Zenoh key chunk"),
        (["--log-level", "bogus"], r"argument --log-level: invalid choice: 'BOGUS'"),
        (["--calibration-timeout", "-1"], r"calibration timeout must be a finite number of s > 0, got -1.0"),
        (["--calibration-timeout", "nan"], r"calibration timeout must be a finite number of s > 0, got nan"),
        (["--latency-ms", "nan"], r"latency must be in \[0, 1000\] ms, got nan ms"),
        (["--latency-ms", "-5"], r"latency must be in \[0, 1000\] ms"),
    ],
)
def test_vision_controller_rejects(argv, match, capsys):
    assert exit_code(controller_cli, argv) == 2
    assert re.search(match, one_line_error(capsys, "vision-controller"))
