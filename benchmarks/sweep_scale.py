"""A large sweep end to end against its own kernel: ticks/s, where the wall time goes, peak memory.

    python benchmarks/sweep_scale.py [--flights 100000] [--small 0] [--duration 10]
                                     [--chunk-size N] [--controller pid] [--repeat 2]
                                     [--kernel-batch 4096] [--no-xla-options]

Runs a sweep of ``--flights`` flights of ``--duration`` s with the default scenario, a random delay
and gyro bias scale per flight (two random axes), in a fresh process split into one JAX device per
CPU core, with an empty persistent compilation cache (so the compile is paid, as in a first run).
``--chunk-size`` defaults to the sweep's own default. In the same process, after the sweep, the
kernel alone runs a batch of ``--kernel-batch`` flights (default 4,096: the kernel at full speed;
its first run compiles it unless the chunks used that kernel, then the best of ``--repeat``) and
gives the kernel's ticks/s. Prints

* ``kernel ticks/s``, ``end-to-end ticks/s`` (flights x ticks over the wall time of the whole
  command, interpreter start to table on disk) and the line ``end-to-end / kernel: <x>``;
* the breakdown of that wall time: start-up (interpreter and imports), compile, axis draws (the
  flight tables), kernel (waiting for the devices' results), dispatch (queueing the kernel calls:
  padding, copies to the devices), host per chunk (the rest of a chunk's host work: parameters,
  metric columns), writing (the chunk files), classification,
  merge (reading the chunks back, sorting, writing ``results.parquet``), other (manifest, set-up);
* the peak resident memory. ``--small N`` first runs an ``N``-flight sweep the same way, so that a
  flat memory profile shows as equal peaks.

``--no-xla-options``: the kernels compile without ``engine.parallel.CPU_COMPILER_OPTIONS`` (the
A/B of those options at full size).

The timers wrap the engine's functions (``sweep.flight_table``, ``sweep.add_status``,
``results.write_table``, ...) by monkeypatching in the child process; the engine's own code is not
changed for the measurement. With the engine's pipelining (the next chunk is dispatched before the
last one's host work) the host parts overlap the kernel, so "kernel" is the time the host WAITED
for results, not the devices' busy time.

Attempts and their measured effect: ``docs/performance.md`` ("Sweeps end to end").
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

CHILD = textwrap.dedent(
    """
    import time
    T_START = time.perf_counter()
    import json, resource, sys
    from mfsmc_jax.engine.parallel import use_cpu_devices
    use_cpu_devices()
    import jax
    import numpy as np
    from mfsmc_jax.runtime import enable_compilation_cache
    from mfsmc_jax.engine import sweep, results, parallel
    import os
    if os.environ.get("SWEEP_SCALE_NO_XLA_OPTIONS"):
        parallel.CPU_COMPILER_OPTIONS = {}  # the kernels as before the engine's XLA options
    enable_compilation_cache()  # $MFSMC_JAX_CACHE: a fresh folder, so the compile is paid
    T_IMPORTED = time.perf_counter()

    spent = {}
    def timed(module, name, label=None, pick=None):
        if not hasattr(module, name):  # another version of the engine
            return
        fn = getattr(module, name)
        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                lab = pick(*a, **k) if pick else label
                spent[lab] = spent.get(lab, 0.0) + time.perf_counter() - t
        setattr(module, name, wrapper)

    timed(sweep, "flight_table", "axis draws")
    timed(sweep, "add_status", "classification")
    timed(sweep, "collect_batch", "kernel (waited)")
    timed(sweep, "dispatch_batch", "dispatch")
    if not hasattr(sweep, "collect_batch"):  # an engine without pipelining
        timed(sweep, "run_batch", "kernel (waited)")
    timed(results, "write_table", pick=lambda path, table: "merge" if path.name == "results.parquet" else "writing")
    timed(results, "read_chunks", "merge")
    for name in ("start_chunk", "finish_chunk") if hasattr(sweep, "start_chunk") else ("run_chunk",):
        timed(sweep, name, "chunk host (all)")

    cfg, out, chunk = sys.argv[1], sys.argv[2], int(sys.argv[3])
    repeat = int(sys.argv[4])
    sw = sweep.load_sweep(cfg)
    chunk = chunk or sw.chunk_size
    n_dev = len(jax.local_devices())
    t0 = time.perf_counter()
    table = sweep.run_sweep(sw, out, chunk_size=chunk, n_devices=n_dev, progress=False)
    t1 = time.perf_counter()
    compile_s = sum(parallel.COMPILE_SECONDS.values())
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    # the kernel alone: a batch of --kernel-batch flights (compiled already if it is the chunk's)
    law = sw.controllers[0]
    ids = np.arange(min(int(sys.argv[5]), sw.flights_per_controller))
    ft = sweep.flight_table(sw, ids)
    p = sweep.batched_params(sw, ft)
    cfg_law = sw.config_for(law)
    parallel.run_batch(p, ids, sw.noise, cfg_law, n_dev)  # compiles it, if the chunks did not use it
    best = float("inf")
    for _ in range(repeat):
        s = time.perf_counter()
        parallel.run_batch(p, ids, sw.noise, cfg_law, n_dev)
        best = min(best, time.perf_counter() - s)
    n_ticks = sw.config.n_ticks
    print(json.dumps(dict(
        flights=len(table), chunk=chunk, ticks=n_ticks, peak_mib=peak,
        startup=T_IMPORTED - T_START, sweep=t1 - t0, compile=compile_s, spent=spent,
        kernel_ticks_s=len(ids) * n_ticks / best,
        counts=table.status.value_counts().to_dict())))
    """
)


def sweep_toml(flights: int, duration: float, controller: str) -> str:
    return textwrap.dedent(
        f"""
        [scenario]
        duration = {duration}
        [sweep]
        controllers = ["{controller}"]
        seeds = {flights}
        seed = 0
        [sweep.random]
        "delay.input" = {{ uniform = [0.0, 0.01] }}
        "sensors.gyro_bias_scale" = {{ uniform = [0.0, 2.0] }}
        """
    )


def run(flights: int, args, tmp: Path) -> dict:
    cfg = tmp / f"sweep_{flights}.toml"
    cfg.write_text(sweep_toml(flights, args.duration, args.controller))
    out = tmp / f"out_{flights}"
    env = dict(os.environ, MFSMC_JAX_CACHE=str(tmp / f"cache_{flights}"))
    if args.no_xla_options:
        env["SWEEP_SCALE_NO_XLA_OPTIONS"] = "1"
    started = time.perf_counter()
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            CHILD,
            str(cfg),
            str(out),
            str(args.chunk_size),
            str(args.repeat),
            str(args.kernel_batch),
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    if r.returncode:
        sys.exit(r.stderr)
    res = json.loads(r.stdout.strip().splitlines()[-1])
    res["command"] = time.perf_counter() - started  # interpreter start to exit, seen from outside
    return res


def report(r: dict) -> None:
    ticks = r["flights"] * r["ticks"]
    wall = r["startup"] + r["sweep"]
    e2e = ticks / wall
    s = dict(r["spent"])
    host = s.pop("chunk host (all)", 0.0)
    # the compile happens inside the first dispatch (or, in an engine without it, the first run_batch)
    pipelined = "dispatch" in s
    kernel = s.get("kernel (waited)", 0.0)
    dispatch = s.get("dispatch", 0.0)
    parts = {
        "start-up": r["startup"],
        "compile": r["compile"],
        "axis draws": s.get("axis draws", 0.0),
        "kernel (waited)": kernel if pipelined else kernel - r["compile"],
        "dispatch": dispatch - r["compile"] if pipelined else 0.0,
        "host per chunk": host - dispatch - s.get("axis draws", 0.0) - s.get("classification", 0.0) - kernel,
        "writing": s.get("writing", 0.0),
        "classification": s.get("classification", 0.0),
        "merge": s.get("merge", 0.0),
    }
    parts["other"] = wall - sum(parts.values())
    print(
        f"{r['flights']:,} flights of {r['ticks']} ticks, chunks of {r['chunk']}, "
        f"peak RSS {r['peak_mib']:.0f} MiB, status {r['counts']}"
    )
    print(f"kernel ticks/s: {r['kernel_ticks_s']:,.0f}")
    print(
        f"end-to-end ticks/s: {e2e:,.0f}  (wall {wall:.1f} s; the child process with the kernel-alone runs: {r['command']:.1f} s)"
    )
    print(f"end-to-end / kernel: {e2e / r['kernel_ticks_s']:.2f}")
    print(
        f"sweep alone (no start-up, no compile) / kernel: "
        f"{ticks / (r['sweep'] - r['compile']) / r['kernel_ticks_s']:.2f}"
    )
    for name, sec in parts.items():
        print(f"  {name:<16} {sec:8.2f} s  {100 * sec / wall:5.1f}%")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=100_000)
    ap.add_argument("--small", type=int, default=0)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--chunk-size", type=int, default=0, help="0: the sweep's default")
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--repeat", type=int, default=2, help="kernel runs, the best counts")
    ap.add_argument("--kernel-batch", type=int, default=4096, help="flights of the kernel-alone batch")
    ap.add_argument(
        "--no-xla-options", action="store_true", help="compile without engine.parallel.CPU_COMPILER_OPTIONS"
    )
    args = ap.parse_args()
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1/5/15 min)")
    with tempfile.TemporaryDirectory() as d:
        for n in [n for n in (args.small, args.flights) if n]:
            report(run(n, args, Path(d)))
    print(f"load after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
