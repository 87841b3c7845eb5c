"""Measured speed of this machine, kept between runs, for honest time estimates.

Every sweep records, per control law and chunk size (to the nearest power of two), the
closed-loop ticks per second per device it ran at and how long its kernel took to compile (or to
load from the persistent compilation cache) into ``rates.json`` in the cache folder (``$MFSMC_JAX_CACHE``, else
``~/.cache/mfsmc_jax``; ``MFSMC_JAX_CACHE=off`` keeps nothing). ``sweep --dry-run`` then
estimates from what was measured here, and a sweep announces how long a compile took last time.
Entries are per host name, so a shared home directory serves several machines.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any, NamedTuple

from mfsmc_jax.runtime import cache_dir

# Without a measurement: a laptop-class core's PID figure of benchmarks/throughput.py, and a
# compile of ~15 s per law.
FALLBACK_TICKS_PER_S = 1.0e6
FALLBACK_COMPILE_S = 15.0


class Rate(NamedTuple):
    """One law's measured speed on this host, at one chunk size."""

    ticks_per_s: float  # closed-loop ticks per second per device, compile excluded
    compile_s: float  # the kernel's compile (or load from the persistent cache) [s]
    when: str  # ISO date of the measurement
    devices: int  # devices of that run
    chunk_size: int  # flights per kernel call of that run (small batches run far slower per tick)


def _path() -> Path | None:
    folder = cache_dir()
    return None if folder is None else folder / "rates.json"


def _load() -> dict[str, Any]:
    path = _path()
    if path is None or not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}  # a damaged store is only a lost estimate
    return data if isinstance(data, dict) else {}


def _bucket(chunk_size: int) -> int:
    """Chunk sizes are kept per power of two: a rate depends on the batch, not on its last bit."""
    return 2 ** round(math.log2(max(chunk_size, 1)))


def lookup(law: str, chunk_size: int | None = None) -> Rate | None:
    """The last measurement of ``law`` on this host at the chunk size nearest ``chunk_size``
    (on a log scale; any when None), if any."""
    entries = _load().get(platform.node(), {}).get(law)
    if not isinstance(entries, dict):
        return None
    rates = []
    for bucket, e in entries.items():
        try:
            rates.append(
                Rate(
                    float(e["ticks_per_s"]),
                    float(e["compile_s"]),
                    str(e["when"]),
                    int(e["devices"]),
                    int(bucket),
                )
            )
        except (TypeError, KeyError, ValueError):
            continue
    if not rates:
        return None
    target = math.log2(max(chunk_size or rates[-1].chunk_size, 1))
    return min(rates, key=lambda r: abs(math.log2(r.chunk_size) - target))


def record(law: str, ticks_per_s: float, compile_s: float, devices: int, chunk_size: int) -> None:
    """Store a measurement (silently skipped when the cache is off or not writable)."""
    path = _path()
    if path is None or not (math.isfinite(ticks_per_s) and ticks_per_s > 0):
        return
    data = _load()
    laws = data.setdefault(platform.node(), {})
    if not isinstance(laws.get(law), dict) or "ticks_per_s" in laws[law]:
        laws[law] = {}  # no entry yet, or one of an older layout
    laws[law][str(_bucket(chunk_size))] = {
        "ticks_per_s": round(ticks_per_s, 1),
        "compile_s": round(max(compile_s, 0.0), 2),
        "when": time.strftime("%Y-%m-%d"),
        "devices": devices,
    }
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        pass


class Estimate(NamedTuple):
    seconds: float
    measured: tuple[str, ...]  # laws whose figures were measured here
    guessed: tuple[str, ...]  # laws estimated from the fallback figures


def estimate(ticks_per_law: dict[str, int], devices: int, chunk_size: int) -> Estimate:
    """Wall time of flying ``ticks`` closed-loop ticks of each law on ``devices`` devices in
    chunks of ``chunk_size`` flights.

    A law measured on this host uses its own rate at the nearest chunk size (per device, scaled by
    the device count) and compile time; the others the fallback figures. Device scaling is taken
    as linear: on CPU the devices are cores, which is what the measurement ran on.
    """
    seconds, measured, guessed = 0.0, [], []
    for law, ticks in ticks_per_law.items():
        rate = lookup(law, chunk_size)
        if rate is None:
            seconds += ticks / (FALLBACK_TICKS_PER_S * devices) + FALLBACK_COMPILE_S
            guessed.append(law)
        else:
            seconds += ticks / (rate.ticks_per_s * devices) + rate.compile_s
            measured.append(law)
    return Estimate(seconds, tuple(measured), tuple(guessed))
