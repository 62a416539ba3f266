"""The cameras as measuring instruments: stereo triangulation."""

# stereo triangulation of the ball's centre
from .triangulation import triangulate, triangulate_many

__all__ = ["triangulate", "triangulate_many"]
