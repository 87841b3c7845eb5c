"""The same sweep on a local Dask cluster of 1 and of 2 workers: flights/s and the speed-up.

    python benchmarks/cluster_scale.py [--flights 4096] [--duration 1.0] [--chunk-sizes 64 256 1024]
                                       [--workers 1 2] [--controller pid]

For each worker count it starts a local cluster (one process per worker, one thread each, as
``mfsmc-jax sweep --engine dask --workers N`` does), compiles the kernel of every chunk size on
every worker with one warm-up task each (so compile time is left out), then runs the whole sweep
of ``--flights`` flights through :func:`mfsmc_jax.engine.sweep.run_sweep` once per chunk size,
chunk files, merge and all. It prints wall time and flights/s per (workers, chunk size), and the
ratio of each worker count's flights/s to the first's. It also checks that every run gave the same
table.

How chunk size and worker count relate to throughput: a worker runs one chunk at a time on its
own device, so N workers run N chunks at once and flights/s grows with N while there are at least
N chunks in flight (flights / chunk size >= N, better several per worker so the last round is not
half empty) and while the workers have a core (or GPU) each. Each task costs a fixed overhead
(scheduling, the transfer of its rows to the client, one Parquet file written there, a few ms in
all), which a larger chunk spreads over more flights; but a chunk larger than flights / N leaves
workers idle. Each chunk size is one compiled kernel per law and worker (compiled once, or loaded
from the persistent compilation cache).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from sweep_scale import sweep_toml  # the same random sweep (benchmarks/ is on sys.path when run)


def warm_up(engine, sw, chunk_size: int) -> float:
    """Compile the chunk size's kernel on every worker (one pinned task each); returns seconds."""
    from mfsmc_jax.engine.cluster import compute_chunk
    from mfsmc_jax.runtime import build_versions

    t0 = time.perf_counter()
    client = engine.client
    law = sw.controllers[0]
    futures = [
        client.submit(
            compute_chunk,
            law,
            0,
            min(chunk_size, sw.flights_per_controller),
            raw=sw.raw,
            overrides=list(sw.overrides),
            digest=sw.digest(),
            chunk_size=chunk_size,
            n_devices=engine.n_devices,
            expected=build_versions(),
            workers=[address],
            allow_other_workers=False,
            pure=False,
        )
        for address in client.nthreads()
    ]
    client.gather(futures)
    return time.perf_counter() - t0


def main() -> None:
    import pandas as pd

    from mfsmc_jax.engine import sweep
    from mfsmc_jax.engine.cluster import DaskEngine

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=4096)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--chunk-sizes", type=int, nargs="+", default=[64, 256, 1024])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--controller", default="pid")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cfg = tmp / "sweep.toml"
        cfg.write_text(sweep_toml(args.flights, args.duration, args.controller))
        sw = sweep.load_sweep(cfg)
        print(
            f"{sw.n_flights} flights of {args.duration:g} s ({sw.config.n_ticks} ticks), {args.controller}; "
            f"local clusters of {', '.join(map(str, args.workers))} worker(s), one thread each"
        )
        print(
            f"{'workers':>7} {'chunk':>6} {'chunks':>6} {'compile [s]':>11} {'wall [s]':>9} {'flights/s':>10}"
        )
        rates: dict[tuple[int, int], float] = {}
        reference: pd.DataFrame | None = None
        for n in args.workers:
            with DaskEngine(workers=n) as engine:
                for chunk in args.chunk_sizes:
                    compile_s = warm_up(engine, sw, chunk)
                    t0 = time.perf_counter()
                    table = sweep.run_sweep(
                        sw, tmp / f"out_{n}_{chunk}", chunk_size=chunk, progress=False, engine=engine
                    )
                    wall = time.perf_counter() - t0
                    rates[n, chunk] = len(table) / wall
                    if reference is None:
                        reference = table
                    else:
                        pd.testing.assert_frame_equal(reference, table)  # whatever the workers and chunks
                    n_chunks = len(sweep.chunks(sw, sweep.effective_chunk_size(sw, chunk)))
                    print(
                        f"{n:>7} {chunk:>6} {n_chunks:>6} {compile_s:>11.1f} {wall:>9.2f} {rates[n, chunk]:>10,.0f}"
                    )
        base = args.workers[0]
        for chunk in args.chunk_sizes:
            ratios = ", ".join(
                f"{n} workers {rates[n, chunk] / rates[base, chunk]:.2f}x" for n in args.workers[1:]
            )
            print(f"chunk {chunk}: flights/s relative to {base} worker(s): {ratios}")
        print("every run gave the same table")


if __name__ == "__main__":  # the local clusters' worker processes start by importing this file
    main()
