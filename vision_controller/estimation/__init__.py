"""Identifying the throw from observations and predicting its flight."""

# the thesis's linear regression on triangulated samples
# the robust fit of a throw in air to image rays
from .drag_fit import DragEstimate, DragFitConfig, DragPrior, identify_with_drag

# the flight in air: drag ODE, RK4 and sensitivities
from .flight import STATE_SIZE, FlightSolution, crossing_times, integrate

# the loop latency measured from the robot's states
from .loop_latency import LatencyEstimator

# where and when the throw crosses the catch plane
from .prediction import CATCH_PLANE_X_M, Crossing, predict_crossing
from .regression import (
    GRAVITY_M_S2,
    MIN_OBSERVATIONS,
    MIN_SAMPLES,
    ThrowEstimate,
    identify,
    identify_from_rays,
    ray_observations,
)

__all__ = [
    "GRAVITY_M_S2",
    "MIN_OBSERVATIONS",
    "MIN_SAMPLES",
    "ThrowEstimate",
    "identify",
    "identify_from_rays",
    "ray_observations",
    "STATE_SIZE",
    "FlightSolution",
    "crossing_times",
    "integrate",
    "DragEstimate",
    "DragFitConfig",
    "DragPrior",
    "identify_with_drag",
    "CATCH_PLANE_X_M",
    "Crossing",
    "predict_crossing",
    "LatencyEstimator",
]
