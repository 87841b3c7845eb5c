"""Small batches: a search's generation of 8-64 flights against a 4,096-flight batch, per flight.

    python benchmarks/small_batch.py [--batches 8 64 4096] [--duration 2] [--repeats 5]
                                     [--controllers pid mfsmc_state]

For each law, in one process split into one JAX device per CPU core: the compile of each batch
size's kernel (``run_batch``'s first call, less a run), then its steady rate (best of
``--repeats`` calls after the compile), as flights/s and closed-loop ticks/s, on every device and
on one; then the line ``per-flight rate 64 / 4096: <x>`` (goal: >= 0.5) and, from the one-device
calls, the least-squares split of a call's time per tick into a fixed cost ``a`` and a cost per
flight-tick ``b`` (``t(n) = a + b n``): the bound ``64 b / (a + 64 b)`` on a 64-flight batch. Small batches are where
``tune``, ``falsify`` and ``margin`` spend their time; their kernels compile once per command (one
batch size per run: ``parallel._COMPILED``) and load from the persistent compilation cache in a
later run. The measured figures: ``docs/performance.md`` ("Small batches").
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[8, 64, 4096])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--controllers", nargs="+", default=["pid", "mfsmc_state"])
    args = ap.parse_args()
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (1/5/15 min), {os.cpu_count()} cores")

    from mfsmc_jax.engine.parallel import use_cpu_devices

    use_cpu_devices()
    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.engine.parallel import run_batch

    base = mj.default_params()
    n_dev = len(jax.local_devices())
    for law in args.controllers:
        cfg = mj.SimConfig(controller=law, duration=args.duration)
        print(f"{law}: {cfg.n_ticks} ticks per flight")
        print(
            f"{'batch':>6} {'devices':>7} {'compile [s]':>11} {'call [ms]':>9} {'flights/s':>10} {'ticks/s':>12}"
        )
        rate = {}
        for b in args.batches:
            for devices in sorted({n_dev, 1}, reverse=True):
                params = jax.tree.map(lambda x: np.full((b,), x, np.float32), base)
                ids = np.arange(b)
                t0 = time.perf_counter()
                run_batch(params, ids, 0, cfg, devices)
                first = time.perf_counter() - t0
                runs = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    run_batch(params, ids, 0, cfg, devices)
                    runs.append(time.perf_counter() - t0)
                run = min(runs)
                rate[b, devices] = b / run
                print(
                    f"{b:>6} {devices:>7} {first - run:>11.2f} {1e3 * run:>9.1f} {b / run:>10,.0f} "
                    f"{b * cfg.n_ticks / run:>12,.0f}"
                )
        # one device: a call's time per tick t(n) = a + b n (least squares over the batches):
        # a, the tick's fixed cost whatever the width; b, a flight-tick's
        ns = np.array(args.batches, dtype=float)
        per_tick = np.array([n / rate[int(n), 1] / cfg.n_ticks for n in ns])
        if len(ns) >= 2:
            slope, fixed = np.polyfit(ns, per_tick, 1)
            print(
                f"one device: fixed cost per tick {1e6 * fixed:.1f} us, per flight-tick {1e6 * slope:.3f} us "
                f"(64 flights at most {64 * slope / (fixed + 64 * slope):.2f} of the wide rate on that device)"
            )
        big = max(args.batches)
        for b in args.batches:
            if b == big:
                continue
            best = max(rate[b, d] for d in {n_dev, 1})
            print(
                f"per-flight rate {b} / {big}: {best / rate[big, n_dev]:.2f} "
                f"({law}; {b} flights on their faster device count)"
            )
    print(f"load after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
