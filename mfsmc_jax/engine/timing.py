"""Measured speed of this machine, kept between runs, for honest time estimates.

Every sweep records, per control law and chunk size (to the nearest power of two), the
closed-loop ticks per second per device it ran at and how long its kernel took to compile (or to
load from the persistent compilation cache) into ``rates.json`` in the cache folder (``$MFSMC_JAX_CACHE``, else
``~/.cache/mfsmc_jax``; ``MFSMC_JAX_CACHE=off`` keeps nothing). ``sweep --dry-run`` then
estimates from what was measured here, and a sweep announces how long a compile took last time.
Entries are per host name, so a shared home directory serves several machines.

A kernel loaded from the persistent compilation cache is no compile: :class:`CacheWatch` tells
the two apart (JAX's cache hit and miss events) and recovers a loaded kernel's original compile
time from the cache's record of it. An entry keeps the compile time and the load time apart, and
the digests of the kernels this host has cached (:func:`kernel_digest`); an estimate charges a
load for a kernel among them and a compile for any other.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any, NamedTuple

from mfsmc_jax.runtime import cache_dir

# Without a measurement: a laptop-class core's PID figure of benchmarks/throughput.py, a
# compile of ~15 s per law, and a load from the cache of ~2 s where none was timed.
FALLBACK_TICKS_PER_S = 1.0e6
FALLBACK_COMPILE_S = 15.0
FALLBACK_LOAD_S = 2.0
MAX_KERNELS = 64  # cached kernel digests kept per law and chunk size


class Rate(NamedTuple):
    """One law's measured speed on this host, at one chunk size."""

    ticks_per_s: float  # closed-loop ticks per second per device, compile excluded
    compile_s: float | None  # the kernel's compile [s] (None: only loads were timed)
    when: str  # ISO date of the measurement
    devices: int  # devices of that run
    chunk_size: int  # flights per kernel call of that run (small batches run far slower per tick)
    load_s: float | None = None  # its load from the persistent cache [s], None if never loaded
    kernels: tuple[str, ...] = ()  # digests of the kernels cached on this host (kernel_digest)

    def setup_s(self, kernel: str | None) -> float:
        """The seconds before the first chunk flies: a load when ``kernel`` is cached here (and
        the cache is on), else a compile."""
        if kernel is not None and kernel in self.kernels and cache_dir() is not None:
            return (
                self.load_s
                if self.load_s is not None
                else min(FALLBACK_LOAD_S, self.compile_s or FALLBACK_LOAD_S)
            )
        return self.compile_s if self.compile_s is not None else FALLBACK_COMPILE_S


def kernel_digest(*parts: object) -> str:
    """A short digest of what makes one compiled kernel (its static config, device count, batch
    size and parameter tree structure, and the JAX version): equal digests, equal cache entries."""
    import jax

    return hashlib.sha256(repr((jax.__version__, *parts)).encode()).hexdigest()[:16]


_EVENTS = {"hits": 0, "misses": 0, "original_s": 0.0}
_listening = False


def _on_event(event: str, **_: object) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _EVENTS["hits"] += 1
    elif event == "/jax/compilation_cache/cache_misses":
        _EVENTS["misses"] += 1


def _on_duration(event: str, duration_secs: float, **_: object) -> None:
    # a hit's compile time saved plus its retrieval time: the original compile of that kernel
    if event in (
        "/jax/compilation_cache/compile_time_saved_sec",
        "/jax/compilation_cache/cache_retrieval_time_sec",
    ):
        _EVENTS["original_s"] += duration_secs


class CacheWatch:
    """The persistent compilation cache's hits and misses during a ``with`` block, and what the
    hit kernels originally took to compile (``original_s`` [s]); ``loaded``: hits and no miss."""

    def __enter__(self) -> CacheWatch:
        global _listening
        if not _listening:
            import jax

            jax.monitoring.register_event_listener(_on_event)
            jax.monitoring.register_event_duration_secs_listener(_on_duration)
            _listening = True
        self._start = dict(_EVENTS)
        return self

    def __exit__(self, *_: object) -> None:
        self.hits = _EVENTS["hits"] - self._start["hits"]
        self.misses = _EVENTS["misses"] - self._start["misses"]
        self.original_s = _EVENTS["original_s"] - self._start["original_s"]

    @property
    def loaded(self) -> bool:
        return self.hits > 0 and self.misses == 0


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
                    None if e.get("compile_s") is None else float(e["compile_s"]),
                    str(e["when"]),
                    int(e["devices"]),
                    int(bucket),
                    None if e.get("load_s") is None else float(e["load_s"]),
                    tuple(str(k) for k in e.get("kernels", ())),
                )
            )
        except (TypeError, KeyError, ValueError, AttributeError):
            continue
    if not rates:
        return None
    target = math.log2(max(chunk_size or rates[-1].chunk_size, 1))
    return min(rates, key=lambda r: abs(math.log2(r.chunk_size) - target))


def record(
    law: str,
    ticks_per_s: float,
    compile_s: float | None,
    devices: int,
    chunk_size: int,
    *,
    load_s: float | None = None,
    kernel: str | None = None,
) -> None:
    """Store a measurement (silently skipped when the cache is off or not writable).

    ``compile_s``: the kernel's compile (None: not known); ``load_s``: its load from the
    persistent cache when that is what this run did (the last compile then stays on record);
    ``kernel``: its :func:`kernel_digest`, now cached here."""
    path = _path()
    if path is None or not (math.isfinite(ticks_per_s) and ticks_per_s > 0):
        return
    data = _load()
    laws = data.setdefault(platform.node(), {})
    if not isinstance(laws.get(law), dict) or "ticks_per_s" in laws[law]:
        laws[law] = {}  # no entry yet, or one of an older layout
    old = laws[law].get(str(_bucket(chunk_size)))
    old = old if isinstance(old, dict) else {}
    if compile_s is None and load_s is None:  # an old entry's compile_s may be a load: drop it
        compile_s = old.get("compile_s") if "load_s" in old else None
    elif compile_s is None:
        compile_s = old.get("compile_s")
    kernels = [k for k in old.get("kernels", []) if isinstance(k, str) and k != kernel]
    kernels = (kernels + ([kernel] if kernel else []))[-MAX_KERNELS:]
    laws[law][str(_bucket(chunk_size))] = {
        "ticks_per_s": round(ticks_per_s, 1),
        "compile_s": None if compile_s is None else round(max(float(compile_s), 0.0), 2),
        "load_s": round(max(load_s, 0.0), 2) if load_s is not None else old.get("load_s"),
        "kernels": kernels,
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


def estimate(
    ticks_per_law: dict[str, int], devices: int, chunk_size: int, kernels: dict[str, str] | None = None
) -> Estimate:
    """Wall time of flying ``ticks`` closed-loop ticks of each law on ``devices`` devices in
    chunks of ``chunk_size`` flights.

    A law measured on this host uses its own rate at the nearest chunk size (per device, scaled by
    the device count) and, for its kernel (``kernels``: law -> :func:`kernel_digest`), the load
    time when this host has cached that kernel, else the compile time (:meth:`Rate.setup_s`); the
    others the fallback figures. Device scaling is taken as linear: on CPU the devices are cores,
    which is what the measurement ran on.
    """
    seconds, measured, guessed = 0.0, [], []
    for law, ticks in ticks_per_law.items():
        rate = lookup(law, chunk_size)
        if rate is None:
            seconds += ticks / (FALLBACK_TICKS_PER_S * devices) + FALLBACK_COMPILE_S
            guessed.append(law)
        else:
            seconds += ticks / (rate.ticks_per_s * devices) + rate.setup_s((kernels or {}).get(law))
            measured.append(law)
    return Estimate(seconds, tuple(measured), tuple(guessed))
