"""Recordings of one world's Zenoh traffic as MCAP files (docs/recording.md).

``format``: what the file holds; ``reader``: the messages of a file and a run's data from it
(cut files too); ``inspection``: what a file holds, summed up; ``recorder``: recording;
``replay``: republishing one side; ``check``: a live controller against the file (settings, commands).
"""

from .format import RecordingError
from .inspection import Inspection, inspect
from .reader import RecordedMessage, RecordingEnd, load_run, read_messages
from .recorder import Recorder, record
from .replay import ReplayFailed, ReplayResult, replay

__all__ = [
    "Inspection",
    "RecordedMessage",
    "Recorder",
    "RecordingEnd",
    "RecordingError",
    "ReplayFailed",
    "ReplayResult",
    "inspect",
    "load_run",
    "read_messages",
    "record",
    "replay",
]
