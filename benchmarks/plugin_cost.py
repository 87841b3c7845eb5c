"""What a plugin law costs: the example LQR's time per tick against pid's, and the shipped laws'
kernels with plugin support against the previous release's.

    python benchmarks/plugin_cost.py [--batch 256] [--duration 2] [--repeats 5]
    python benchmarks/plugin_cost.py --hlo-only        # also runs on the previous release

In one process: the flight kernel (``parallel._run_flights``, one device) of pid and the example
plugin ``lqr`` (examples/plugins/lqr.py), each compiled once, their calls alternated,
best of ``--repeats``: microseconds per closed-loop tick of the batch and the ratio to pid. Then a
digest of each shipped law's lowered program (StableHLO text): run ``--hlo-only`` with the previous
release's interpreter and compare; equal digests mean the same program, so no change in speed.
The measured figures: ``docs/performance.md`` ("Plugin laws").
"""

from __future__ import annotations

import argparse
import hashlib
import time
from pathlib import Path

EXAMPLE = Path(__file__).parents[1] / "examples" / "plugins" / "lqr.py"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--hlo-only", action="store_true")
    args = ap.parse_args()

    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.streams import NOISE, Stream

    b = args.batch
    root = np.asarray(Stream(0, NOISE).root_data())
    ids = np.arange(b, dtype=np.int32)

    def lowered(params, law):
        cfg = mj.SimConfig(controller=law, duration=args.duration)
        batch = jax.tree.map(lambda x: np.full((b,), x, np.float32), params)
        fn = jax.jit(lambda p, i, r: parallel._run_flights(p, i, r, cfg))
        return fn.lower(batch, ids, root), (batch, ids, root), cfg

    shipped = ("pid", "mfsmc_state")
    print(f"jax {jax.__version__}, mfsmc_jax from {Path(mj.__file__).parent}")
    for law in shipped:
        text = lowered(mj.default_params(), law)[0].as_text()
        print(f"{law}: program digest {hashlib.sha256(text.encode()).hexdigest()[:16]} (batch {b})")
    if args.hlo_only:
        return

    from mfsmc_jax.config.scenario import scenario_from_table

    lqr_params, _ = scenario_from_table({"plugins": [str(EXAMPLE)]})
    kernels = {}
    for law in ("pid", "lqr"):
        low, call, cfg = lowered(lqr_params if law == "lqr" else mj.default_params(), law)
        t0 = time.perf_counter()
        compiled = low.compile(compiler_options=parallel.compiler_options())
        jax.block_until_ready(compiled(*call))
        kernels[law] = (compiled, call, time.perf_counter() - t0, cfg.n_ticks)
    runs: dict[str, list[float]] = {law: [] for law in kernels}
    for _ in range(args.repeats):
        for law, (compiled, call, _, _) in kernels.items():
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*call))
            runs[law].append(time.perf_counter() - t0)
    per_tick = {law: 1e6 * min(runs[law]) / kernels[law][3] for law in kernels}
    print(f"batch {b}, {args.duration:g} s flights, one device, best of {args.repeats}")
    print(f"{'law':>12} {'compile [s]':>11} {'us/tick':>8} {'/ pid':>6}")
    for law in kernels:
        print(
            f"{law:>12} {kernels[law][2]:>11.1f} {per_tick[law]:>8.1f} {per_tick[law] / per_tick['pid']:>6.2f}"
        )


if __name__ == "__main__":
    main()
