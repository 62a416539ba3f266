"""Recordings of one world's Zenoh traffic as MCAP files: format, reader, inspection, recorder,
replay and the replay check (docs/recording.md)."""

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
