"""Cost of the linear stability analysis (mfsmc_jax.analysis.linear.analyse) against flying the points.

    python benchmarks/linear_cost.py [--points 64] [--laws pid mfsmc_state]
                                     [--max-delays 0.02 0.25] [--repeats 3] [--flight-duration 10]

For each law and ``max_delay`` buffer size: ``--points`` parameter points (input delays spread
over ``[0, max_delay]``, everything else default) are analysed in one batch. Printed: the
linear state's size N and the number of JVP columns K (the delay lines' unread rows are unit
columns, not JVPs), the first call (compile + run), then the best of ``--repeats`` warm calls
split into the device kernel (trim, Jacobian) and the host (eigenvalues), and seconds per
point (``--xla-default``: with XLA's default optimisation instead of the module's
level-0 backend, which compiles faster and runs slower). For scale, the same points flown once as ``--flight-duration`` s flights
(``simulate_batch``, float32, compile apart) on the same machine.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import mfsmc_jax as mj
from mfsmc_jax.analysis import linear


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--laws", nargs="+", default=["pid", "mfsmc_state"])
    ap.add_argument("--max-delays", type=float, nargs="+", default=[0.02, 0.25])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--flight-duration", type=float, default=10.0)
    ap.add_argument(
        "--xla-default",
        action="store_true",
        help="compile with XLA's default options instead of linear.COMPILER_OPTIONS",
    )
    args = ap.parse_args()

    if args.xla_default:
        linear.COMPILER_OPTIONS.clear()
    n = args.points
    print(f"compiler options: {linear.COMPILER_OPTIONS or 'XLA defaults'}")
    print(f"JAX {jax.__version__}, {jax.local_devices()[0].device_kind}, {n} points per batch")
    head = (
        f"{'law':>12} {'max_delay':>9} {'N':>5} {'K':>5} {'first [s]':>9} {'device [s]':>10} "
        f"{'host [s]':>8} {'s/point':>8} {'flight s/point':>14}"
    )
    print(head)
    for law in args.laws:
        for md in args.max_delays:
            cfg = mj.SimConfig(controller=law, max_delay=md)
            d = np.linspace(0.0, md, n).astype(np.float32)
            pb = jax.tree.map(lambda v: np.full((n,), v, np.float32), mj.default_params())
            pb = mj.replace_path(pb, "delay.input", d)
            t0 = time.perf_counter()
            linear.analyse(pb, cfg)
            first = time.perf_counter() - t0
            dev = host = float("inf")
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                lin = linear.linearise(pb, cfg)
                t1 = time.perf_counter()
                linear.columns(lin)
                t2 = time.perf_counter()
                dev, host = min(dev, t1 - t0), min(host, t2 - t1)
            lay = lin.layout
            n_line = sum(pc.rows for pc in lay.pieces if pc.col is not None and pc.rows > lin.period + 1)
            n_lines = sum(1 for pc in lay.pieces if pc.col is not None and pc.rows > lin.period + 1)
            K = lay.size - n_line + n_lines * (lin.period + 1)
            # the same points flown
            fcfg = mj.SimConfig(controller=law, max_delay=md, duration=args.flight_duration)
            keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(n))
            pj = jax.tree.map(jnp.asarray, pb)
            jax.block_until_ready(mj.simulate_batch(pj, keys, fcfg))
            t0 = time.perf_counter()
            jax.block_until_ready(mj.simulate_batch(pj, keys, fcfg))
            fly = time.perf_counter() - t0
            print(
                f"{law:>12} {md:>9.3f} {lay.size:>5d} {K:>5d} {first:>9.1f} {dev:>10.2f} "
                f"{host:>8.2f} {(dev + host) / n:>8.4f} {fly / n:>14.4f}"
            )


if __name__ == "__main__":
    main()
