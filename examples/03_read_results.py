"""Read what a run leaves behind: its report (JSON) and its recording (MCAP), and sum them up.

.venv/bin/catchlab run --throws 3 --report out/run.json --record out/run.mcap
.venv/bin/python examples/03_read_results.py out/run.json out/run.mcap
"""

import argparse
import json
from collections import Counter
from pathlib import Path

import protocol
from harness.mcap import read_messages


def main(report_path: Path, recording_path: Path) -> None:
    report = json.loads(report_path.read_text())
    summary = report["summary"]
    print(f"report: {summary['caught']} of {summary['throws']} throws caught ({report['settings']['profile']} cell)")
    for throw in report["throws"]:
        why = "caught" if throw["caught"] else f"missed ({throw.get('miss_reason') or throw['reason']})"
        print(f"  throw {throw['throw_id']}: {why} after {throw['frames']} frames")

    schemas, commands = Counter(), Counter()
    with read_messages(recording_path) as stream:
        for recorded in stream:
            schemas[recorded.schema_name] += 1
            message = recorded.message
            if isinstance(message, protocol.JointCommand):
                commands[message.throw_id] += 1
            elif isinstance(message, protocol.ThrowEvent) and message.event == "end":
                verdict = "caught" if message.caught else "missed"
                print(f"recording: throw {message.throw_id} {verdict}, {commands[message.throw_id]} joint commands")
        whole = "cut short" if stream.end.truncated else "complete"
        print(f"recording: {sum(schemas.values())} messages, file {whole}")
    for name, count in sorted(schemas.items()):
        print(f"  {name:26s} {count:6d}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="sum up a run's report and recording")
    parser.add_argument("report", type=Path, help="the JSON of catchlab run --report")
    parser.add_argument("recording", type=Path, help="the MCAP of catchlab run --record")
    args = parser.parse_args()
    main(args.report, args.recording)
