"""The cameras as measuring instruments: stereo triangulation."""

# stereo triangulation of the ball's centre
from .triangulation import StereoPair, triangulate

__all__ = ["StereoPair", "triangulate"]
