"""The cameras as measuring instruments: stereo triangulation, and the cell's calibration."""

# calibration: board corners and intrinsics, poses against the robot, time offsets, the file, its errors
from .calibration_error import CameraError, CatchRegionError, camera_error, catch_region_error, distortion_error_px
from .calibration_file import (
    CALIBRATION_FORMAT_VERSION,
    CalibrationFileError,
    CameraCalibration,
    CellCalibration,
    decode_calibration,
    encode_calibration,
    read_calibration,
    write_calibration,
)

# the procedure: the arm's stops and timing moves, the walk through them, the cell solved from it
from .calibration_plan import CalibrationPlan, move_time_s, nearest_neighbour_order, plan_calibration
from .calibration_solve import (
    BoardCalibration,
    CalibrationFailed,
    CellResult,
    board_rms_px,
    calibrate_board,
    centroid_sigma_px,
    solve_calibration,
    timing_offsets,
)
from .calibration_walk import CalibrationWalk, StopRecord, TimingRecord, WalkSettings, settled_since
from .extrinsics import (
    CATCH_REGION_WORLD_M,
    CameraModel,
    ExtrinsicsResult,
    FlangePlan,
    calibrate_extrinsics,
    initial_pose,
    plan_flange_poses,
    project_px,
    target_points,
)
from .intrinsics import (
    INTRINSIC_NAMES,
    MIN_CORNERS,
    CornerView,
    IntrinsicsResult,
    calibrate_intrinsics,
    check_view,
    detect_charuco,
    undistort_px,
)

# the calibrated rig: the file's cameras in the controller's world, their detections corrected
from .rig import CalibratedCamera, CameraCorrection, calibrated_cameras
from .time_offset import MIN_FRAMES, TimeOffsetResult, estimate_time_offset

# stereo triangulation of the ball's centre
from .triangulation import StereoPair, triangulate

__all__ = [
    "StereoPair",
    "triangulate",
    "CornerView",
    "INTRINSIC_NAMES",
    "IntrinsicsResult",
    "MIN_CORNERS",
    "calibrate_intrinsics",
    "check_view",
    "detect_charuco",
    "undistort_px",
    "CATCH_REGION_WORLD_M",
    "CameraModel",
    "ExtrinsicsResult",
    "FlangePlan",
    "calibrate_extrinsics",
    "initial_pose",
    "plan_flange_poses",
    "project_px",
    "target_points",
    "MIN_FRAMES",
    "TimeOffsetResult",
    "estimate_time_offset",
    "CALIBRATION_FORMAT_VERSION",
    "CalibrationFileError",
    "CameraCalibration",
    "CellCalibration",
    "decode_calibration",
    "encode_calibration",
    "read_calibration",
    "write_calibration",
    "CameraError",
    "CatchRegionError",
    "camera_error",
    "catch_region_error",
    "distortion_error_px",
    "CalibratedCamera",
    "CameraCorrection",
    "calibrated_cameras",
    "CalibrationPlan",
    "move_time_s",
    "nearest_neighbour_order",
    "plan_calibration",
    "CalibrationWalk",
    "StopRecord",
    "TimingRecord",
    "WalkSettings",
    "settled_since",
    "BoardCalibration",
    "CalibrationFailed",
    "CellResult",
    "board_rms_px",
    "calibrate_board",
    "centroid_sigma_px",
    "solve_calibration",
    "timing_offsets",
]
