"""The calibration file: a round trip gives the calibration back; a missing or malformed file is refused."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from calibration_helpers import built_cell

from vision_controller.cameras.calibration_file import (
    CalibrationFileError,
    CameraCalibration,
    CellCalibration,
    decode_calibration,
    encode_calibration,
    read_calibration,
    write_calibration,
)
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE


def _calibration(seed: int = 1) -> CellCalibration:
    cell = built_cell(seed)
    cameras = tuple(
        CameraCalibration.from_model(cam, cell.true[cam], CAMERA_SIZE, 0.0312 + 0.01 * k, 0.17, 30)
        for k, cam in enumerate(CAMERA_IDS)
    )
    return CellCalibration(cameras, "2026-12-22T03:00:00+00:00")


def test_write_then_read_gives_the_calibration_back(tmp_path):
    calibration = _calibration()
    path = tmp_path / "cell.yaml"
    write_calibration(path, calibration)
    assert read_calibration(path) == calibration
    assert hash(read_calibration(path)) == hash(calibration)
    model = calibration.camera("cam3").model()
    np.testing.assert_array_equal(model.T_base_camera, built_cell(1).true["cam3"].T_base_camera)
    np.testing.assert_array_equal(model.K, built_cell(1).true["cam3"].K)


def test_the_file_is_a_camera_info_block_per_camera():
    document = yaml.safe_load(encode_calibration(_calibration()))
    block = document["cameras"][0]
    assert block["camera_name"] == "cam2" and block["distortion_model"] == "plumb_bob"
    assert (block["image_width"], block["image_height"]) == CAMERA_SIZE
    assert block["camera_matrix"]["rows"] == 3 and len(block["camera_matrix"]["data"]) == 9
    assert block["distortion_coefficients"]["cols"] == 5
    assert len(block["T_base_camera"]["data"]) == 16 and block["views"] == 30
    with pytest.raises(KeyError, match="no camera 'cam9'"):
        _calibration().camera("cam9")


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(CalibrationFileError, match="nope.yaml: no such calibration file"):
        read_calibration(tmp_path / "nope.yaml")


def _edit(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: "cameras: [", "not valid YAML"),
        (lambda t: "", r"Expected `object`, got `null`"),
        (lambda t: _edit(t, "version: 1", "version: 2"), "format version 2, this reader reads 1"),
        (lambda t: _edit(t, "views: 30", "views: thirty"), r"Expected `int`, got `str` - at `\$.cameras\[0\].views`"),
        (lambda t: _edit(t, "  views: 30\n", "  views: 30\n  lens: zoom\n"), "unknown field `lens`"),
        (lambda t: _edit(t, "  time_offset_s: 0.0312\n", ""), "missing required field `time_offset_s`"),
        (lambda t: _edit(t, "plumb_bob", "rational_polynomial"), "distortion_model: expected 'plumb_bob'"),
        (lambda t: _edit(t, "cols: 5", "cols: 4"), r"cameras\[0\].distortion_coefficients: expected 1x5"),
        (lambda t: _edit(t, "date: '2026-12-22T03:00:00+00:00'", "date: yesterday"), "date: expected ISO 8601"),
        (lambda t: _edit(t, "camera_name: cam3", "camera_name: cam2"), "expected distinct camera names"),
        (lambda t: _edit(t, "image_width: 320", "image_width: 0"), "image size must be positive"),
        (lambda t: _edit(t, "version: 1", "version: !!python/object/apply:os.getcwd []"), "not valid YAML"),
    ],
)
def test_a_malformed_file_is_refused_saying_where(edit, message):
    text = encode_calibration(_calibration())
    with pytest.raises(CalibrationFileError, match=message):
        decode_calibration(edit(text), source="cell.yaml")


def test_matrices_that_mean_nothing_are_refused():
    document = yaml.safe_load(encode_calibration(_calibration()))
    bad_k = yaml.safe_load(yaml.safe_dump(document))
    bad_k["cameras"][0]["camera_matrix"]["data"][6] = 0.5
    with pytest.raises(CalibrationFileError, match=r"cameras\[0\].camera_matrix: not a camera matrix"):
        decode_calibration(yaml.safe_dump(bad_k), source="cell.yaml")
    bad_t = yaml.safe_load(yaml.safe_dump(document))
    bad_t["cameras"][1]["T_base_camera"]["data"][0] = 2.0
    with pytest.raises(CalibrationFileError, match=r"cameras\[1\].T_base_camera: not a rigid transform"):
        decode_calibration(yaml.safe_dump(bad_t), source="cell.yaml")
    short = yaml.safe_load(yaml.safe_dump(document))
    short["cameras"][0]["camera_matrix"]["data"].pop()
    with pytest.raises(CalibrationFileError, match=r"camera_matrix.data: expected 9 numbers, got 8"):
        decode_calibration(yaml.safe_dump(short), source="cell.yaml")
    infinite = yaml.safe_load(yaml.safe_dump(document))
    infinite["cameras"][0]["time_offset_s"] = float("nan")
    with pytest.raises(CalibrationFileError, match=r"time_offset_s: expected a finite number"):
        decode_calibration(yaml.safe_dump(infinite), source="cell.yaml")
