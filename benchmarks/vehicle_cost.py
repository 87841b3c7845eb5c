"""What the vehicles cost (issue 35): the default kernels unchanged, and each vehicle's time per tick.

    python benchmarks/vehicle_cost.py [--batch 256] [--duration 2] [--repeats 5]
    python benchmarks/vehicle_cost.py --hlo-only      # also runs on main (the previous build)

First a digest of the lowered program (StableHLO text) of each shipped law on the default
scenario: run ``--hlo-only`` with main's interpreter and compare; equal digests mean the same
program, so the vehicle mechanism cannot have slowed the default kernels. Then, in one process,
the flight kernel (``parallel._run_flights``, one device) of ``pid`` on each shipped vehicle (the
crazyflie2's gyro yaw and the hummingbird's barometer are static options, each its own
compile), the calls alternated, best of ``--repeats``: microseconds per closed-loop tick and the
ratio to ardrone2's.
"""

from __future__ import annotations

import argparse
import hashlib
import time

import jax
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--hlo-only", action="store_true")
    args = ap.parse_args()

    import mfsmc_jax as mj
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.streams import NOISE, Stream

    b = args.batch
    root = np.asarray(Stream(0, NOISE).root_data())
    ids = np.arange(b, dtype=np.int32)

    def lowered(params, cfg):
        batch = jax.tree.map(lambda x: np.full((b,), x, np.float32), params)
        fn = jax.jit(lambda p, i, r: parallel._run_flights(p, i, r, cfg))
        return fn.lower(batch, ids, root), (batch, ids, root)

    print(f"jax {jax.__version__}, mfsmc_jax from {mj.__file__}")
    for law in ("pid", "mfsmc_input", "mfsmc_state", "smc", "hosm"):
        cfg = mj.SimConfig(controller=law, duration=args.duration)
        text = lowered(mj.default_params(), cfg)[0].as_text()
        print(f"{law}: program digest {hashlib.sha256(text.encode()).hexdigest()[:16]} (batch {b})")
    if args.hlo_only:
        return

    from mfsmc_jax.vehicles import vehicle_names, vehicle_scenario

    runs = {}
    for name in vehicle_names():
        params, config = vehicle_scenario(name, (f"duration={args.duration}",))
        low, call = lowered(params, config)
        compiled = low.compile()
        jax.block_until_ready(compiled(*call))
        runs[name] = (compiled, call)
    best = {name: np.inf for name in runs}
    for _ in range(args.repeats):
        for name, (compiled, call) in runs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*call))
            best[name] = min(best[name], time.perf_counter() - t0)
    ticks = b * round(args.duration * 400)
    base = best["ardrone2"]
    for name, seconds in best.items():
        print(f"pid on {name:12s} {1e6 * seconds / ticks:.3f} us per tick, ratio {seconds / base:.3f}")


if __name__ == "__main__":
    main()
