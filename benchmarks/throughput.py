"""Closed-loop throughput: JAX (lax.scan + vmap, sharded over CPU cores) against a NumPy loop.

    python benchmarks/throughput.py [--controller pid] [--duration 2] [--batches 1 256 4096 16384 65536]
                                    [--numpy-batch 4096] [--numpy-duration 0.5] [--devices N]
                                    [--max-delays 0.02 0.5] [--delay-controller mfsmc_state]

Measures closed-loop ticks per second (flights x ticks / wall time) of the default flight for
each batch size, compile time apart, with the batch split over all CPU cores as JAX devices; then
the same flights with the vectorised NumPy implementation of the same loop
(``tests/reference_numpy.py``: batch over flights, Python loop over ticks), and prints the
ratio from the same run. The JAX flights draw their noise inside the loop, and so does the NumPy
baseline of the ratio (``numpy.random.Generator.standard_normal`` each tick, as a hand-written
loop would); the NumPy loop fed precomputed noise is timed too, for reference.

Batches wider than ``parallel.sub_batch`` flights per device run as several calls of one kernel
of that size (the flights' state then fits the L2 cache); the line ``throughput <largest> /
4096`` is the cliff check (goal: >= 1). The XLA cost analysis of one vmapped control tick (1024
flights, per flight-tick: flops, transcendentals, bytes accessed; :func:`tick_cost`) is printed
for the law.

Delay-line cost: the same flight of ``--delay-controller`` (a law with a delay line of its own
in the actuator model) at batch ``--numpy-batch`` is compiled and run with each ``--max-delays``
buffer size, and the compile time and throughput are printed relative to the first. The delay
line is a ring buffer (one row written, two gathered per tick), so both ratios should stay near
1 (the issue's goal: within 20% from ``max_delay = 0.02`` to ``0.5``).

Attempts on the tick (issue 11), each measured against the code before it in one process, the
kernels compiled side by side and run alternately (best of 6-8 runs, pid, 2048 flights of 2 s on
2 devices; this machine's runs vary by +-25%, so only same-run pairs are compared):

* Where the time went: XLA's CPU fusion makes one kernel per output and re-evaluates shared
  inputs in each. The sines and cosines of the three plant angles were evaluated 59 times per
  tick instead of 6, the reference's sine of the theta manoeuvre in every kernel reading it;
  replacing them by a cheap stand-in ran 4.46 -> 5.66 (plant) and -> 5.25 M ticks/s (reference).
  ``lax.optimization_barrier`` does not stop it (XLA's CPU pipeline removes barriers before
  fusion: 4.54 -> 4.56, not kept).
* Kept: the carry holds the sines and cosines of the plant's angles, made once where the angles
  are (4.52 -> 5.25); the reference drawn for blocks of ticks before they run (-> 5.44), both
  6.80 M. Tables change by float32 round-off (sin in another kernel: 1e-7 relative).
* Kept: the noise drawn for blocks of 8 ticks as one array, 4 Threefry-2x32 hashes per tick (the
  counter (k, j), both words used) instead of ``jax.random.normal(fold_in(key, k), (8,))``'s 9,
  with the hash's rounds in a loop: unrolled (alone 6x faster), XLA fused the whole chain into
  the kernel that lays the block out for the tick loop (3.3-3.8 M against 7.1-8.1 M). Blocks of 4, 16, 32 ticks: 5.96, 5.75, 5.79
  against 6.82 M for 8 (16 ticks of inputs no longer fit the cache beside the carry). The key
  words not broadcast to the counters' shape inside the loop: 7.4 -> 7.8 M.
* Kept: a growth window's statistics (a log and square roots per DOF) entered into the fit once
  per block instead of at every tick: 7.1 -> 7.4 M (then ``metrics.flush`` of a window stashed at
  the tick it closed; now windows open on the block grid, below; windows at least 0.1 s).
* Kept: float32 ``atan2`` by a polynomial (XLA's runs element by element: 9.3 against 0.8 ns per
  value) and the differentiator's ``|e|^(2/3)`` as ``exp(2/3 log|e|)`` (6.1 against 1.4 ns):
  7.8 -> 8.4-8.8 M.
* Not kept: JAX's Threefry unrolled (the same bits, 4.68 -> 4.44); the noise carried from block
  to block (3.9 M: its layout); the noise as one array per channel (3.5-4.0 M).
* Left: noise (zeros instead: +30%), the other metric accumulators (~10%), and the compile time.

Second round, on compile time and memory traffic (separate processes, one to three runs each,
so only large differences count; pid unless named, 2048 flights of 2 s on 2 devices):

* Kept: growth windows open at the first tick of a block (``metrics.open_window``, once per
  block) instead of closing at any tick with the closed window's 18 sums stashed per tick for
  the block's end: the stash and its 18 selects go, and the tick body's copies fall from 66 to
  49 (170 -> 149 fusions). 8.7 -> 9.2 M ticks/s (``mfsmc_state`` 8.4 -> 8.6, 8.6 -> 9.1 M),
  compile 5.0 -> 4.6 s (5.4 -> 5.1 s), XLA's traffic 7.99 -> 7.38 kB per flight-tick (9.45 ->
  8.84). Flights that do not diverge are bit for bit as before where windows are whole blocks
  (all shipped configs: 2048 flights of 2 s, 512 of 12 s with 0.5 s windows; tested on a signal
  in tests/test_growth.py). Without the stash at all (growth wrong, an upper bound): +5-9%.
  Found on the way: a diverged flight's last window was emptied at the next window boundary
  (the 2 of the 512 that diverged changed; now tested against the NumPy reference).

* Where a compile goes (JAX profiler, pid, 5.0 s): HLO passes 1.3 s (the SPMD partitioner and
  Shardy 0.9 s of it), the fusion emitters 2.4 s of CPU on 2 threads for 215 kernels, LLVM 1.6 s
  on one thread, thunk emission 0.7 s; tracing and lowering 1.2 s before that. All of it grows
  with the program: 454 fusions, 207 of them the metric accumulators', 192 in the code that runs
  once (initial carry, finalize).
* The floor: the loop without the metric accumulators and without noise (plant, sensors,
  estimator and law only: 229 fusions) compiles in 3.7-4.0 s (``mfsmc_state`` 4.1-4.3 s) against
  5.5-6.7 s (5.8-6.1 s) for the whole loop, and XLA counts 5.8 kB per flight-tick (7.5 kB). A
  third of the compile time (1.6 s, of 4.9 s at d4153c8) and half of the traffic (5.2 kB, of
  10.4 kB counted the same way before issue 11's first round) are below what the bare loop costs
  on this XLA (jaxlib 0.10.2, CPU).
* Not kept: the per-DOF metrics as (4,) arrays instead of 4 scalars (one kernel for four DOFs):
  fusions 454 -> 363, XLA's traffic 7.99 -> 7.21 kB (``mfsmc_state`` 9.45 -> 8.77), compile
  unchanged (6.3 against 5.8 s), flights slower, 8.1 -> 5.7 M (8.1 -> 5.0 M): under ``vmap`` the
  arrays are (flights, 4), and kernels over a minor axis of 4 vectorise badly.
* Not kept: the tick loop unrolled by 2 (``lax.scan(unroll=2)``): compile 5.7 -> 7.7 s, 8.2 ->
  3.2 M (XLA fuses across the two ticks and recomputes); the metrics returned as one stacked
  array (no change in compile, 5.8-6.3 against 5.6-6.0 s); ``shard_map`` instead of the SPMD
  partitioner, or one device: no clear change (5.8, 6.1 against 6.5 s in a loaded run).
* XLA options (``XLA_FLAGS``): ``xla_cpu_opt_preset=CPU_OPT_PRESET_FAST_COMPILE`` -4% compile;
  ``xla_cpu_use_fusion_emitters=false`` -25% compile but 8.4 -> 4.8 M; ``xla_backend_optimization_level``
  1: 5.2 s, 7.1 M, 0: 4.5 s, 1.3 M (loaded run); ``xla_cpu_prefer_vector_width=512``: no clear
  change; ``xla_cpu_copy_insertion_use_region_analysis``: +25% compile, 61 instead of 66 copies.
* The tick body holds 66 copy kernels beside its 170 fusions: XLA copies a carry leaf when its old
  value is still read after its new value is written (the growth window stash, the plant state
  read by the metrics). They are 632 of the standalone tick's 7,624 bytes per flight; left.
* Compiling the three laws of ``sweeps/quick.toml`` in three threads: 18.5 s against 17.7-18.9 s
  one after the other (XLA already uses both cores).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"  # the NumPy reference lives with the tests


def tick_cost(base, cfg, batch: int = 1024) -> dict:
    """XLA's cost analysis of one control tick vmapped over ``batch`` flights, per flight: the
    tick's body (``closed_loop.make_step``) plus an eighth of drawing a block of 8 ticks' inputs
    (``closed_loop.tick_inputs``), as ``simulate`` runs them."""
    import jax
    import numpy as np

    from mfsmc_jax.flight.closed_loop import initial_carry, make_step, tick_inputs

    params = jax.tree.map(lambda x: np.full((batch,), x, np.float32), base)
    keys = jax.vmap(jax.random.key)(np.arange(batch))
    carry = jax.vmap(lambda p: initial_carry(p, cfg))(params)
    block = 8
    inputs = jax.vmap(lambda p, k: tick_inputs(p, k, np.arange(block), cfg))(params, keys)
    one = jax.tree.map(lambda x: x[:, 0], inputs)

    def analyse(fn, *args):
        analysis = jax.jit(jax.vmap(fn)).lower(*args).compile().cost_analysis()
        return analysis[0] if isinstance(analysis, list) else analysis

    step = analyse(lambda p, c, x: make_step(p, cfg, open_windows=False)(c, x)[0], params, carry, one)
    draw = analyse(lambda p, k: tick_inputs(p, k, np.arange(block), cfg), params, keys)
    return {
        k: (float(step.get(k, float("nan"))) + float(draw.get(k, float("nan"))) / block) / batch
        for k in ("flops", "transcendentals", "bytes accessed")
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 256, 4096, 16384, 65536])
    ap.add_argument("--numpy-batch", type=int, default=4096)
    ap.add_argument("--numpy-duration", type=float, default=0.5)
    ap.add_argument("--devices", type=int, default=os.cpu_count())
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-delays", type=float, nargs="*", default=[0.02, 0.5])
    ap.add_argument("--delay-controller", default="mfsmc_state")
    args = ap.parse_args()

    from mfsmc_jax.engine.parallel import use_cpu_devices

    use_cpu_devices(args.devices)
    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.engine.parallel import run_batch

    sys.path.insert(0, str(TESTS))
    from jax_noise import noise_for
    from reference_numpy import simulate_numpy

    base = mj.default_params()
    cfg = mj.SimConfig(controller=args.controller, duration=args.duration)
    n_dev = len(jax.local_devices())
    print(
        f"JAX {jax.__version__}, {n_dev} x {jax.local_devices()[0].device_kind}, "
        f"controller {args.controller}, {cfg.n_ticks} ticks per flight"
    )
    print(f"{'batch':>7} {'devices':>7} {'compile [s]':>11} {'run [s]':>9} {'ticks/s':>12}")
    best = {}
    for b in args.batches:
        devices = n_dev if b % n_dev == 0 else 1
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
        best[b] = b * cfg.n_ticks / run
        print(f"{b:>7} {devices:>7} {first - run:>11.2f} {run:>9.3f} {best[b]:>12,.0f}")

    from mfsmc_jax.engine.parallel import sub_batch

    one = jax.tree.map(lambda x: np.full((1,), x, np.float32), base)
    print(f"sub-batch: {sub_batch(one, cfg)} flights per device per kernel call")
    if 4096 in best:
        print(f"throughput {max(args.batches)} / 4096: {best[max(args.batches)] / best[4096]:.2f}")
    cost = tick_cost(base, cfg)
    print(
        f"XLA cost of one vmapped tick, per flight-tick: {cost['flops']:,.0f} flop, "
        f"{cost['transcendentals']:,.0f} transcendentals, {cost['bytes accessed']:,.0f} bytes accessed"
    )

    nb = args.numpy_batch
    ncfg = mj.SimConfig(controller="pid", duration=args.numpy_duration)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(0), i))(np.arange(nb))
    noise = noise_for(keys, ncfg.n_ticks)
    t0 = time.perf_counter()
    simulate_numpy(base, noise, ncfg)
    t_pre = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    simulate_numpy(base, lambda k: rng.standard_normal((8, nb)), ncfg)
    t_np = time.perf_counter() - t0
    np_rate = nb * ncfg.n_ticks / t_np
    print(
        f"NumPy loop: batch {nb}, {ncfg.n_ticks} ticks: {t_np:.2f} s with its own noise, "
        f"{np_rate:,.0f} ticks/s ({nb * ncfg.n_ticks / t_pre:,.0f} ticks/s fed precomputed noise)"
    )
    largest = max(args.batches)
    same = nb if nb in best else largest
    print(
        f"ratio JAX/NumPy at batch {same}: {best[same] / np_rate:.1f}x; "
        f"JAX at the largest batch ({largest}): {best[largest]:,.0f} ticks/s"
    )

    if args.max_delays:
        b = nb
        devices = n_dev if b % n_dev == 0 else 1
        params = jax.tree.map(lambda x: np.full((b,), x, np.float32), base)
        ids = np.arange(b)
        print(f"delay line: {args.delay_controller}, batch {b}, delay.input = 3 ms")
        print(
            f"{'max_delay':>9} {'buffer':>6} {'compile [s]':>11} {'ticks/s':>12} "
            f"{'compile ratio':>13} {'ticks/s ratio':>13}"
        )
        ref = None
        for md in args.max_delays:
            dcfg = mj.SimConfig(controller=args.delay_controller, duration=args.duration, max_delay=md)
            t0 = time.perf_counter()
            run_batch(params, ids, 0, dcfg, devices)
            first = time.perf_counter() - t0
            runs = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                run_batch(params, ids, 0, dcfg, devices)
                runs.append(time.perf_counter() - t0)
            run = min(runs)
            rate, comp = b * dcfg.n_ticks / run, first - run
            ref = ref or (comp, rate)
            print(
                f"{md:>9g} {dcfg.buffer_len:>6} {comp:>11.2f} {rate:>12,.0f} "
                f"{comp / ref[0]:>13.2f} {rate / ref[1]:>13.2f}"
            )


if __name__ == "__main__":
    main()
