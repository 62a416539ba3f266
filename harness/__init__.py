"""The loopback harness (``catchlab``): runs the world server and the vision controller as two
processes over Zenoh, watches the traffic, reports, records and replays (docs/harness.md)."""

from .loopback import RunFailed, run_loopback
from .rundata import RunData, ThrowRecord
from .settings import RunSettings

__all__ = ["RunData", "RunFailed", "RunSettings", "ThrowRecord", "run_loopback"]
