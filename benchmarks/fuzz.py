"""Fuzz the decoder at volume: crashes (anything but ProtocolError) and the cost of a rejection.

    .venv/bin/python benchmarks/fuzz.py [--per-type 100000] [--seed 0]

For each message type it decodes ``--per-type`` generated payloads: valid messages, byte-level
mutations of them (flips, overwrites, insertions, deletions, truncations, splices), type confusion
in every field (each field replaced by any MessagePack value), hostile array maps (shapes of many
or huge dimensions, wrong dtypes and lengths), non-str map keys, and huge or deep payloads up to
1 MB (shape lists of 10^5 entries, 10^6 nested empty containers, 1000-level nesting, megabyte ids,
over-limit sizes). It prints, per type and in total: payloads, crashes (must be 0), the slowest
rejection of a payload of at most 1 MB (must be under 10 ms) and the p99 of rejections.

Times are per decode call, CPU time of this thread (``time.thread_time``) so that other processes
on a shared machine do not inflate them; the slowest payloads are re-timed best-of-5 and both
figures are shown, with wall-clock time beside them.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from dataclasses import dataclass, field

import msgpack
import numpy as np

from protocol import SCHEMAS, ProtocolError, decode, encode
from protocol.conventions import DecisionStatus
from protocol.fields import field_specs
from protocol.messages import Image

ONE_MB = 2**20


# --- valid messages, from the field specs (so fields added later are fuzzed too) ---------------


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _value(rng: np.random.Generator, name: str, spec) -> object:
    if spec.optional and rng.random() < 0.3:
        return None
    low = 0 if spec.minimum is None else spec.minimum
    if spec.kind == "int":
        return int(rng.integers(max(low, 1) if spec.minimum == 1 else low, 400))
    if spec.kind == "float":
        return float(rng.uniform(low, low + 3.0))
    if spec.kind == "bool":
        return bool(rng.random() < 0.5)
    if spec.kind == "str":
        return "".join(rng.choice(list("abcxyz _-é"), size=int(rng.integers(0, 12))))
    if spec.kind == "id":
        return f"id{int(rng.integers(1000))}"
    if spec.kind == "bytes":
        return rng.bytes(int(rng.integers(0, 32)))
    if spec.kind == "ids":
        return [f"id{i}" for i in range(int(rng.integers(1, 5)))]
    return rng.normal(size=spec.shape)


def valid_message(rng: np.random.Generator, cls):
    kwargs = {name: _value(rng, name, spec) for name, spec in field_specs(cls)}
    if cls.__name__ == "CameraInfo":
        fx, fy = rng.uniform(100, 2000, 2)
        kwargs["K"] = np.array([[fx, rng.normal(), 160.0], [0.0, fy, 120.0], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = _rotation(rng), rng.normal(size=3)
        kwargs["T_world_camera"] = T
    elif cls is Image:
        h, w = int(rng.integers(1, 60)), int(rng.integers(1, 60))
        kwargs.update(encoding="rgb8", height=h, width=w, data=rng.bytes(h * w * 3))
    elif cls.__name__ == "ThrowEvent":
        kwargs["event"] = "start" if rng.random() < 0.5 else "end"
        if kwargs["event"] == "end":
            kwargs.update(
                reason=kwargs["reason"] or "crossed", caught=bool(kwargs["caught"]), frames=kwargs["frames"] or 0
            )
    elif cls.__name__ == "GripperMarkers":
        n = len(kwargs["names"])
        kwargs.update(colors_rgb=rng.integers(0, 256, (n, 3)), positions_tool_m=rng.normal(0, 0.1, (n, 3)))
    elif cls.__name__ == "ControllerTrace":
        kwargs["status"] = str(rng.choice([s.value for s in DecisionStatus]))
    return cls(**kwargs)


# --- hostile payloads ------------------------------------------------------------------------

_SCALARS = [None, True, False, 0, -1, 2**63 - 1, 2**63, 2**64 - 1, -(2**63), 1.5, float("nan"), float("inf"), -0.0]


def any_value(rng: np.random.Generator, depth: int = 0) -> object:
    r = rng.random()
    if depth > 3 or r < 0.55:
        choice = int(rng.integers(0, 8))
        if choice == 0:
            return _SCALARS[int(rng.integers(len(_SCALARS)))]
        if choice == 1:
            return int(rng.integers(-(2**62), 2**62))
        if choice == 2:
            return float(rng.normal() * 10.0 ** int(rng.integers(-300, 300)))
        if choice == 3:
            return "".join(rng.choice(list("ab/*$?# \t\x00é<f8"), size=int(rng.integers(0, 10))))
        if choice == 4:
            return rng.bytes(int(rng.integers(0, 24)))
        if choice == 5:
            return msgpack.ExtType(int(rng.integers(0, 128)), rng.bytes(int(rng.integers(0, 9))))
        if choice == 6:
            return msgpack.Timestamp(int(rng.integers(0, 2**33)), int(rng.integers(0, 10**9)))
        return str(rng.choice(["<f8", "rgb8", "start", "end", "predicted", "catchlab.Image", "cam2"]))
    if r < 0.75:
        return [any_value(rng, depth + 1) for _ in range(int(rng.integers(0, 6)))]
    if r < 0.9:
        return {_any_key(rng): any_value(rng, depth + 1) for _ in range(int(rng.integers(0, 6)))}
    return any_array_map(rng)


def _any_key(rng: np.random.Generator) -> object:
    r = rng.random()
    if r < 0.6:
        return str(rng.choice(["dtype", "shape", "data", "schema", "version", "frame", "x"]))
    if r < 0.85:
        return rng.bytes(int(rng.integers(0, 6)))
    return int(rng.integers(-3, 3))


def any_array_map(rng: np.random.Generator) -> dict:
    dims = int(rng.integers(0, 12))
    pick = rng.random(dims)
    shape = [
        0
        if p < 0.15
        else int(rng.integers(0, 2**63))
        if p < 0.35
        else 2**64 - 1
        if p < 0.4
        else int(rng.integers(1, 7))
        for p in pick
    ]
    m = {
        "dtype": "<f8" if rng.random() < 0.8 else any_value(rng, 4),
        "shape": shape if rng.random() < 0.85 else any_value(rng, 4),
        "data": rng.bytes(8 * int(np.prod(shape[:3], dtype=float) % 40)) if rng.random() < 0.85 else any_value(rng, 4),
    }
    for key in list(m):
        if rng.random() < 0.05:
            del m[key]
    return m


def mutate(rng: np.random.Generator, payload: bytes, donors: list[bytes]) -> bytes:
    b = bytearray(payload)
    for _ in range(int(rng.integers(1, 5))):
        op, at = int(rng.integers(0, 6)), int(rng.integers(0, len(b) + 1))
        if op == 0 and at < len(b):
            b[at] ^= 1 << int(rng.integers(0, 8))
        elif op == 1 and at < len(b):
            b[at] = int(rng.integers(0, 256))
        elif op == 2:
            b[at:at] = rng.bytes(int(rng.integers(1, 9)))
        elif op == 3:
            del b[at : at + int(rng.integers(1, 9))]
        elif op == 4:
            del b[at:]
        else:
            donor = donors[int(rng.integers(len(donors)))]
            start = int(rng.integers(0, len(donor)))
            b[at:at] = donor[start : start + int(rng.integers(1, 64))]
    return bytes(b)


def _pack(wire: object) -> bytes:
    return msgpack.packb(wire, use_bin_type=True)


class Huge:
    """Large hostile payloads, built once (packing a million objects is slow) and reused."""

    def __init__(self, cls) -> None:
        wire = msgpack.unpackb(encode(valid_message(np.random.default_rng(1), cls)), raw=False)
        arrays = [n for n, s in field_specs(cls) if s.kind == "array"] or ["unknown_array"]
        scalar = next(n for n, s in field_specs(cls) if s.kind != "array")
        budget = ONE_MB - 1024
        hostile = [
            # A decoder freeze once found: an array map with a 10^5-entry shape of big numbers.
            {arrays[0]: {"dtype": "<f8", "shape": [2**62 + 1] * 100_000, "data": b""}},
            {arrays[0]: {"dtype": "<f8", "shape": [0] * 40, "data": b""}},  # more dims than NumPy has
            {arrays[0]: {"dtype": "<f8", "shape": [2**32, 2**32, 2**32], "data": b""}},  # beyond 2**63
            {"junk": [[[]] * 1000] * (budget // 1003)},  # 10^6 empty lists in an unknown field
            {"junk": [[{}] * 1000] * (budget // 1003)},  # 10^6 empty maps
            {scalar: [[None] * 1000] * (budget // 1003)},  # 10^6 objects where a scalar goes
            {"junk": list(range(budget // 3))},
            {f"k{i}": None for i in range(100_000)},  # a map of 10^5 entries
            {"world_id": "x" * budget, "camera_id": "y" * 10},
            {"junk": "é" * (budget // 2)},
            {arrays[0]: {"dtype": "<f8", "shape": [budget // 8], "data": b"\0" * (budget - 64)}},
            {arrays[0]: {"dtype": "<f8", "shape": [6], "data": b"\0" * budget}},
            {"pad": b"\0" * (8 * ONE_MB)},  # over every limit
        ]
        schema_last = {k: v for k, v in wire.items() if k != "schema"} | {"schema": wire["schema"]}
        self.payloads = [
            _pack(base | extra | tail)
            for extra in hostile
            # as written; schema last (nothing is refused by size before the walk); and a bad
            # field after the hostile part (refused only after walking it)
            for base, tail in ((wire, {}), (schema_last, {}), (wire, {"version": "1"}))
        ] + [
            b"\x81\xa6schema" + b"\x91" * 1023 + b"\xc0",
            b"\x81\xa6schema" + b"\x91" * (budget - 16) + b"\xc0",  # deeper than msgpack's stack
            b"\x81\xa6schema" + b"\x81\xa1k" * 300_000 + b"\xc0",
            b"\xdc\xff\xff" + b"\xc0" * 65535,
            b"\xdf\xff\xff\xff\xff",  # a map header claiming 2**32 entries, then nothing
            b"\xc6\x7f\xff\xff\xff" + b"\0" * 64,  # a bin claiming 2 GB
        ]

    def draw(self, rng: np.random.Generator) -> bytes:
        payload = self.payloads[int(rng.integers(len(self.payloads)))]
        if rng.random() < 0.5:  # keep the hostile part, disturb the rest
            at = int(rng.integers(0, min(len(payload), 4096)))
            payload = payload[:at] + bytes([int(rng.integers(256))]) + payload[at + 1 :]
        return payload


def generate(rng: np.random.Generator, cls, huge: Huge, donors: list[bytes]) -> bytes:
    r = rng.random()
    msg = valid_message(rng, cls)
    if r < 0.10:
        return encode(msg)
    if r < 0.40:
        return mutate(rng, encode(msg), donors)
    wire = msgpack.unpackb(encode(msg), raw=False)
    names = ["schema", "version", *(n for n, _ in field_specs(cls))]
    if r < 0.75:  # type confusion
        for _ in range(int(rng.integers(1, 4))):
            name = names[int(rng.integers(len(names)))]
            if rng.random() < 0.15:
                wire.pop(name, None)
            else:
                wire[name] = any_value(rng)
        return _pack(wire)
    if r < 0.88:  # hostile array maps, or arrays where scalars go
        name = names[int(rng.integers(len(names)))]
        wire[name] = any_array_map(rng)
        return _pack(wire)
    if r < 0.95:  # foreign keys at top level or inside an array map
        key = _any_key(rng)
        target = [v for v in wire.values() if isinstance(v, dict)]
        (target[int(rng.integers(len(target)))] if target and rng.random() < 0.5 else wire)[key] = any_value(rng)
        return _pack(wire)
    return huge.draw(rng)


# --- the run ---------------------------------------------------------------------------------


@dataclass
class Tally:
    payloads: int = 0
    accepted: int = 0
    crashes: list = field(default_factory=list)
    reject_s: list = field(default_factory=list)  # (cpu_s, wall_s, size, payload) of rejections <= 1 MB


def timed_decode(payload: bytes) -> tuple[str, float, float, BaseException | None]:
    cpu, wall = time.thread_time(), time.perf_counter()
    try:
        decode(payload)
        outcome, error = "accepted", None
    except ProtocolError:
        outcome, error = "rejected", None
    except Exception as exc:  # noqa: BLE001 - what this benchmark exists to find
        outcome, error = "crash", exc
    return outcome, time.thread_time() - cpu, time.perf_counter() - wall, error


def best_of(payload: bytes, n: int = 5) -> tuple[float, float]:
    times = [timed_decode(payload)[1:3] for _ in range(n)]
    return min(t[0] for t in times), min(t[1] for t in times)


def run_type(cls, per_type: int, seed: int) -> Tally:
    rng = np.random.default_rng([seed, list(SCHEMAS.values()).index(cls)])
    donors = [encode(valid_message(rng, c)) for c in SCHEMAS.values() for _ in range(5)]
    huge = Huge(cls)
    tally = Tally()
    slowest: list[tuple[float, bytes]] = []
    for _ in range(per_type):
        payload = generate(rng, cls, huge, donors)
        outcome, cpu_s, wall_s, error = timed_decode(payload)
        tally.payloads += 1
        if outcome == "crash":
            tally.crashes.append((payload, error, traceback.format_exception(error)))
        elif outcome == "accepted":
            tally.accepted += 1
        elif len(payload) <= ONE_MB:
            tally.reject_s.append((cpu_s, wall_s))
            slowest.append((cpu_s, payload))
            if len(slowest) > 64:
                slowest.sort(key=lambda t: -t[0])
                del slowest[16:]
    slowest.sort(key=lambda t: -t[0])
    tally.retimed = [(best_of(p), len(p)) for _, p in slowest[:16]]
    return tally


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-type", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.per_type < 1:
        parser.error("--per-type must be >= 1")
    print(
        f"{'type':16s} {'payloads':>9s} {'accepted':>9s} {'crashes':>7s} {'p99 ms':>8s} {'max ms':>8s} "
        f"{'max ms (best of 5)':>19s} {'wall max ms (best of 5)':>24s}"
    )
    worst_cpu, worst_retimed, crashes, total, all_rejects = 0.0, 0.0, 0, 0, []
    for cls in SCHEMAS.values():
        tally = run_type(cls, args.per_type, args.seed)
        cpu = np.array([t[0] for t in tally.reject_s])
        retimed_cpu = max(t[0][0] for t in tally.retimed)
        retimed_wall = max(t[0][1] for t in tally.retimed)
        print(
            f"{cls.__name__:16s} {tally.payloads:9d} {tally.accepted:9d} {len(tally.crashes):7d} "
            f"{1e3 * np.percentile(cpu, 99):8.3f} {1e3 * cpu.max():8.3f} {1e3 * retimed_cpu:19.3f} "
            f"{1e3 * retimed_wall:24.3f}"
        )
        for payload, error, text in tally.crashes[:3]:
            print(f"  CRASH {type(error).__name__}: {error} on {len(payload)} bytes {payload[:80]!r}")
            print("    " + "    ".join(text[-3:]))
        worst_cpu, worst_retimed = max(worst_cpu, cpu.max()), max(worst_retimed, retimed_cpu)
        crashes += len(tally.crashes)
        total += tally.payloads
        all_rejects.append(cpu)
    rejects = np.concatenate(all_rejects)
    print(
        f"total: {total} payloads, {crashes} crashes, {rejects.size} rejections of <= 1 MB: "
        f"p99 {1e3 * np.percentile(rejects, 99):.3f} ms, slowest {1e3 * worst_cpu:.3f} ms "
        f"({1e3 * worst_retimed:.3f} ms re-timed best of 5)"
    )
    return 0 if crashes == 0 and worst_retimed < 0.010 else 1


if __name__ == "__main__":
    sys.exit(main())
