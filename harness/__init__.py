"""The loopback harness (``catchlab``): runs the world server and the vision controller as two
processes over Zenoh, watches the traffic, reports, records and replays.

Where things are: ``settings`` (typed settings of every command), ``loopback`` (one run),
``evaluation`` (a run with its report and figures; sweeps), ``rundata`` (what a run leaves
behind), ``report`` / ``report_schema`` (the JSON report), ``figures`` (the thesis's figures),
``console`` (everything printed), ``processes`` (child processes), ``mcap`` (recordings),
``net`` (router, PKI, secured configs), ``compare`` (pipelines against conditions), ``shards`` /
``cluster`` (parallel runs, Ray), ``view`` (the 3-D view), ``procfs`` / ``hiccups`` / ``stalls``
(what the machine did while a realtime run ran late), ``__main__`` (the command line).
"""

from .loopback import RunFailed, run_loopback
from .rundata import RunData, ThrowRecord
from .settings import RunSettings

__all__ = ["RunData", "RunFailed", "RunSettings", "ThrowRecord", "run_loopback"]
