"""A large sweep end to end: wall time, flights/s and peak memory, flat in the number of flights.

    python benchmarks/sweep_scale.py [--flights 100000] [--small 10000] [--duration 10]
                                     [--chunk-size 4096] [--controller pid]

Runs two sweeps of ``--duration`` s flights with the default scenario, a random delay and gyro
bias scale per flight, each in a fresh process split into one JAX device per CPU core: first
``--small`` flights, then ``--flights``. Prints wall time, flights/s, closed-loop ticks/s and the
peak resident memory of each process, so a flat memory profile shows as equal peaks.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

CHILD = textwrap.dedent(
    """
    import json, resource, sys, time
    from mfsmc_jax.engine.parallel import use_cpu_devices
    use_cpu_devices()
    import jax
    from mfsmc_jax.engine import sweep
    cfg, out, chunk = sys.argv[1], sys.argv[2], int(sys.argv[3])
    sw = sweep.load_sweep(cfg)
    t0 = time.perf_counter()
    table = sweep.run_sweep(sw, out, chunk_size=chunk, n_devices=len(jax.local_devices()), progress=False)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(dict(flights=len(table), wall=wall, peak_mib=peak,
                          ticks=sw.config.n_ticks, counts=table.status.value_counts().to_dict())))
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
    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(cfg), str(out), str(args.chunk_size)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=100_000)
    ap.add_argument("--small", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--chunk-size", type=int, default=4096)
    ap.add_argument("--controller", default="pid")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        print(f"{'flights':>8} {'wall [s]':>9} {'flights/s':>10} {'ticks/s':>12} {'peak [MiB]':>10}  status")
        for n in (args.small, args.flights):
            r = run(n, args, Path(d))
            rate = r["flights"] / r["wall"]
            print(
                f"{r['flights']:>8} {r['wall']:>9.1f} {rate:>10.0f} {rate * r['ticks']:>12,.0f} "
                f"{r['peak_mib']:>10.0f}  {r['counts']}"
            )


if __name__ == "__main__":
    main()
