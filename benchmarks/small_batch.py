"""Small batches: a search's generation of 8-64 flights against a 4,096-flight batch, per flight.

    python benchmarks/small_batch.py [--batches 8 64 4096] [--duration 2] [--repeats 5]
                                     [--controllers pid mfsmc_state] [--options-ab]

For each law, in one process split into one JAX device per CPU core: the compile of each batch
size's kernel (``run_batch``'s first call, less a run), then its steady rate (best of
``--repeats`` calls after the compile), as flights/s and closed-loop ticks/s, on every device and
on one, with a digest of the first 8 flights' metrics (the same flights in every batch: equal
digests are equal numbers, bit for bit, whatever the batch; run under ``XLA_FLAGS=...`` it shows
whether a flag changes them); then the line ``per-flight rate 64 / 4096: <x>`` (goal: >= 0.5) and,
from the one-device calls, the least-squares split of a call's time per tick into a fixed cost
``a`` and a cost per flight-tick ``b`` (``t(n) = a + b n``): the bound ``64 b / (a + 64 b)`` on a
64-flight batch. Small batches are where ``tune``, ``falsify`` and ``margin`` spend their time;
their kernels compile once per batch size, a smaller batch runs on a wider kernel compiled already
where that costs little (``parallel.FIXED_COST_FLIGHTS``; this benchmark turns that off), and they load from the persistent compilation cache in a later run.

``--options-ab``: the engine's XLA options (``parallel.compiler_options()``) against none, on one
device, both kernels compiled in this process and their calls alternated (best of
``--repeats``): time per tick, the ratio, the buffer copies XLA left in each program, and whether
the metrics agree bit for bit. The measured figures: ``docs/performance.md`` ("Small batches").
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import time


def digest(metrics, n: int = 8) -> str:
    """md5 (10 hex digits) of the first ``n`` flights' metrics, every field."""
    import jax
    import numpy as np

    h = hashlib.md5()
    for leaf in jax.tree.leaves(metrics):
        h.update(np.ascontiguousarray(np.asarray(leaf)[:n]).tobytes())
    return h.hexdigest()[:10]


def options_ab(law: str, batches: list[int], duration: float, repeats: int) -> None:
    """The engine's XLA options against none (module docstring)."""
    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.streams import NOISE, Stream

    cfg = mj.SimConfig(controller=law, duration=duration)
    options = parallel.compiler_options()
    print(f"{law}: XLA options {options} against none, one device")
    print(f"{'batch':>6} {'none [us/tick]':>14} {'options':>8} {'ratio':>6} {'copies':>9} {'same bits':>9}")
    root = np.asarray(Stream(0, NOISE).root_data())
    for b in batches:
        params = jax.tree.map(lambda x: np.full((b,), x, np.float32), mj.default_params())
        args = (params, np.arange(b, dtype=np.int32), root)
        fn = jax.jit(lambda p, i, r: parallel._run_flights(p, i, r, cfg))
        compiled = [fn.lower(*args).compile(compiler_options=o) for o in ({}, options)]
        copies = [len(re.findall(r"= \S+ copy\(", c.as_text())) for c in compiled]
        outs = [c(*args) for c in compiled]
        jax.block_until_ready(outs)
        runs: list[list[float]] = [[], []]
        for _ in range(repeats):
            for i, c in enumerate(compiled):
                t0 = time.perf_counter()
                jax.block_until_ready(c(*args))
                runs[i].append(time.perf_counter() - t0)
        t = [1e6 * min(r) / cfg.n_ticks for r in runs]
        same = digest(outs[0], b) == digest(outs[1], b)
        print(
            f"{b:>6} {t[0]:>14.1f} {t[1]:>8.1f} {t[1] / t[0]:>6.2f} {copies[0]:>4}/{copies[1]:<4} {str(same):>9}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[8, 64, 4096])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--controllers", nargs="+", default=["pid", "mfsmc_state"])
    ap.add_argument("--options-ab", action="store_true", help="the engine's XLA options against none")
    args = ap.parse_args()
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (1/5/15 min), {os.cpu_count()} cores")
    print(f"XLA_FLAGS: {os.environ.get('XLA_FLAGS', '(none)')}")

    from mfsmc_jax.engine.parallel import use_cpu_devices

    use_cpu_devices()
    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.engine.parallel import run_batch

    if args.options_ab:
        for law in args.controllers:
            options_ab(law, args.batches, args.duration, args.repeats)
        print(f"load after: {os.getloadavg()[0]:.2f}")
        return
    parallel.FIXED_COST_FLIGHTS = -(1 << 30)  # every batch size on its own kernel
    base = mj.default_params()
    n_dev = len(jax.local_devices())
    for law in args.controllers:
        cfg = mj.SimConfig(controller=law, duration=args.duration)
        print(f"{law}: {cfg.n_ticks} ticks per flight")
        print(
            f"{'batch':>6} {'devices':>7} {'compile [s]':>11} {'call [ms]':>9} {'flights/s':>10} "
            f"{'ticks/s':>12} {'digest':>11}"
        )
        rate = {}
        for b in args.batches:
            for devices in sorted({n_dev, 1}, reverse=True):
                params = jax.tree.map(lambda x: np.full((b,), x, np.float32), base)
                ids = np.arange(b)
                t0 = time.perf_counter()
                m = run_batch(params, ids, 0, cfg, devices)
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
                    f"{b * cfg.n_ticks / run:>12,.0f} {digest(m):>11}"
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
