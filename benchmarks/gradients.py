"""Are gradients through the simulator useful for tuning? (issue 10: the optional optax refinement)

    python benchmarks/gradients.py [--law pid|mfsmc_state|both] [--steps 40] [--duration 2]

For each law, on a tune config's flights (``sweeps/tune_pid_roll.toml``: a 0.1 rad roll step from
hover, 4 flights with random delay and roll-gyro bias, common noise), with the cost's smooth part
``J(g) = mean over flights of sum_d w_d rms_d`` (the tune config's weights; the class penalties
and chattering terms are left out: they are not differentiable), in log-gain coordinates
``u = log g``:

1. **Agreement**: ``jax.grad J`` (reverse mode through ``lax.scan``) against central finite
   differences of the same float32 function at steps h = 0.3, 0.1, 0.03, 0.01 (in u), at the start
   gains: cosine similarity and relative norm of the difference. A gradient is *useful* for
   descent if it agrees with the finite-difference slope at the scale a step moves (h ~ 0.1).
2. **Roughness**: J along the gradient direction on a line of 41 points (|du| <= 0.5): the number
   of sign changes of the discrete second difference beyond float32 round-off tells whether J is
   smooth at the step scale or ragged (chattering laws).
3. **Descent**: CMA-ES (``mfsmc-jax tune``'s loop, 30 generations) against gradient descent
   from the same start given the same wall time, and gradient descent started from CMA-ES's best
   (``--steps`` steps): does a gradient refinement after CMA-ES buy anything? The descent is plain
   normalised-gradient steps in u with backtracking (a step is kept only if the cost fell and no
   flight diverged): past a divergence the smooth part of the cost drops to the RMS of the few
   ticks flown, so an unguarded optimiser (``optax.adam`` at lr 0.05 was tried first) walks off
   the stability cliff: it reached J = 0 within 20 steps, every flight diverged.

Prints one block per law, and the wall time of a flight batch with and without gradients.

Measured (2-core development machine, 2 s roll-step flights, 4 per candidate, one run):

=================================  =========================  =============================
                                   pid (phi kp, ki, kd)       mfsmc_state (lam, sigma, eta)
=================================  =========================  =============================
compile value / value+grad         3.0 s / 15.3 s             3.6 s / 16.9 s
evaluation value / value+grad      11 ms / 68 ms (6.0x)       13 ms / 81 ms (6.2x)
grad vs finite differences         cosine 1.000, rel. 0.2-0.9%  cosine 1.000, rel. 0.3-2.5%
CMA-ES, 30 generations             0.0684 -> 0.0378 (4.6 s)   0.0286 -> 0.0173 (3.1 s)
descent from start, same time      0.0684 -> 0.0386 (32 st.)  0.0286 -> 0.0265 (1 step)
refinement of CMA-ES's best        -1.1% (6 steps, 0.6 s)     0% (no step kept)
=================================  =========================  =============================

So the gradients through the simulator are right (they agree with finite differences), and for
the PID descent is about as good as CMA-ES on three gains; but after CMA-ES a refinement buys
about 1% for the PID and nothing for mfsmc_state, whose best gains sit at the stability edge
(every descent step diverges a flight or raises the cost), while the gradient kernel compiles 5x
longer. ``mfsmc-jax tune`` therefore has no gradient refinement; this benchmark is the record.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

CONFIG = "sweeps/tune_pid_roll.toml"


def _setup(law: str, duration: float):
    """The example's flights for ``law``: its own gains (the PID's roll gains, or lam, sigma, eta)
    with their default bounds, and only the roll error in the cost."""
    import copy

    from mfsmc_jax.config import tune as tcfg
    from mfsmc_jax.config.scenario import read_toml

    raw = copy.deepcopy(read_toml(CONFIG))
    raw["scenario"]["duration"] = duration
    if law != "pid":
        raw["tune"]["gains"] = ["mfsmc.lam", "mfsmc.sigma", "mfsmc.eta"]
        raw["tune"].pop("bounds")
        raw["tune"]["cost"]["chatter_U2"] = 0.0
        raw["tune"].pop("population")
    return tcfg.tune_from_table(raw, law, None, 0)


def _objective(tune):
    """J(u) for u = log(gains), jitted, and its value-and-grad; the batch is the tune's flights."""
    import jax
    import jax.numpy as jnp

    from mfsmc_jax.engine.parallel import flight_key
    from mfsmc_jax.engine.sweep import batched_params, flight_table
    from mfsmc_jax.flight.closed_loop import simulate
    from mfsmc_jax.params import replace_path

    sw = tune.sweep
    ids = np.arange(sw.flights_per_controller)
    base = jax.tree.map(jnp.asarray, batched_params(sw, flight_table(sw, ids)))
    config = sw.config_for(tune.controller)
    weights = {d: float(tune.cost[f"rms_{d}"]) for d in ("z", "phi", "theta", "psi")}

    def J(u):
        g = jnp.exp(u)
        p = base
        for j, path in enumerate(tune.gains):
            p = replace_path(p, path, jnp.full(len(ids), g[j], jnp.float32))

        def one(pp, fid):
            m = simulate(pp, flight_key(sw.seed, fid), config).metrics
            return sum(w * getattr(m, f"rms_{d}") for d, w in weights.items() if w), m.diverged

        costs, diverged = jax.vmap(one)(p, jnp.asarray(ids, jnp.int32))
        return jnp.mean(costs), jnp.any(diverged)

    return jax.jit(lambda u: J(u)[0]), jax.jit(jax.value_and_grad(J, has_aux=True)), jax.jit(J)


def _cosine(a, b) -> float:
    return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-300))


def study(law: str, steps: int, duration: float) -> None:
    import jax.numpy as jnp

    tune = _setup(law, duration)
    J, VG, JD = _objective(tune)
    u0 = jnp.log(jnp.asarray(tune.start, jnp.float32))
    t0 = time.perf_counter()
    J(u0).block_until_ready()
    t1 = time.perf_counter()
    VG(u0)[1].block_until_ready()
    t2 = time.perf_counter()
    for _ in range(3):
        J(u0).block_until_ready()
    t3 = time.perf_counter()
    for _ in range(3):
        VG(u0)[1].block_until_ready()
    t4 = time.perf_counter()
    f_time, g_time = (t3 - t2) / 3, (t4 - t3) / 3
    print(
        f"\n== {law}: {len(tune.gains)} gains {', '.join(tune.gains)}; {tune.flights_per_candidate} flights"
    )
    print(
        f"compile: value {t1 - t0:.1f} s, value+grad {t2 - t1:.1f} s; per evaluation: value {f_time * 1e3:.0f} ms, "
        f"value+grad {g_time * 1e3:.0f} ms ({g_time / f_time:.1f}x)"
    )
    (j0, _), g = VG(u0)
    g = np.asarray(g, np.float64)
    print(f"J(start) = {float(j0):.6g}; |dJ/du| = {np.linalg.norm(g):.4g}")
    for h in (0.3, 0.1, 0.03, 0.01):
        fd = np.array(
            [
                (float(J(u0.at[i].add(h))) - float(J(u0.at[i].add(-h)))) / (2 * h)
                for i in range(len(tune.gains))
            ]
        )
        rel = np.linalg.norm(fd - g) / (np.linalg.norm(fd) + 1e-300)
        print(f"  finite differences h = {h:<5}: cosine {_cosine(fd, g):+.3f}, |fd - grad|/|fd| = {rel:.3f}")

    d = -g / (np.linalg.norm(g) + 1e-300)
    s = np.linspace(-0.5, 0.5, 41)
    line = np.array([float(J(u0 + jnp.asarray(si * d, jnp.float32))) for si in s])
    dd = np.diff(line, 2)
    eps = 1e-6 * np.abs(line).max()
    signs = np.sign(dd[np.abs(dd) > eps])
    flips = int(np.sum(signs[1:] != signs[:-1]))
    best = int(np.argmin(line))
    print(
        f"  J along -grad (|du| <= 0.5, 41 points): min {line[best]:.6g} at du = {s[best]:+.3f}; "
        f"curvature sign changes {flips} of {len(signs) - 1}"
    )

    lo, hi = np.log(np.asarray(tune.lo)), np.log(np.asarray(tune.hi))
    JD(u0)[0].block_until_ready()  # compiled before any timing

    def descend(u_start, seconds: float | None, steps: int | None):
        """Gradient descent in log gain with backtracking: a step is kept only if no flight
        diverged and the cost fell (J is flat, 0, past a divergence: no gradient warns of it)."""
        u = jnp.asarray(u_start, jnp.float32)
        (j, _), gr = VG(u)
        j, step, evals, t0 = float(j), 0.2, 1, time.perf_counter()
        done = 0
        while (seconds is None or time.perf_counter() - t0 < seconds) and (steps is None or done < steps):
            gr = np.asarray(gr, np.float64)
            if not np.all(np.isfinite(gr)) or np.linalg.norm(gr) == 0:
                break
            d = -gr / np.linalg.norm(gr)
            for _ in range(8):
                cand = jnp.asarray(np.clip(np.asarray(u) + step * d, lo, hi), jnp.float32)
                jc, div = JD(cand)
                evals += 1
                if not bool(div) and float(jc) < j:
                    break
                step /= 2
            else:
                break
            u = cand
            (j_new, _), gr = VG(u)
            evals += 1
            j, step, done = float(j_new), min(2 * step, 0.5), done + 1
        return u, j, evals, done, time.perf_counter() - t0

    # CMA-ES (the tune loop; its kernel compiled by a first call) for 30 generations.
    from mfsmc_jax.analysis.search import Box, minimise
    from mfsmc_jax.engine import tune as eng

    ev = eng.FlightEvaluator(tune, 1)
    ev(np.array([tune.start] * tune.population))
    started = time.perf_counter()
    res = minimise(
        ev,
        tune.start,
        Box.of(tune.lo, tune.hi),
        sigma0=tune.sigma0,
        population=tune.population,
        generations=30,
        seed=0,
        names=tune.gains,
        per_candidate=tune.flights_per_candidate,
    )
    cma_s = time.perf_counter() - started
    u_cma = jnp.log(jnp.asarray(res.best, jnp.float32))
    j_cma = float(J(u_cma))  # rescored on the smooth J (the tune cost adds class penalties)
    print(
        f"  CMA-ES, 30 generations x {tune.population} ({30 * tune.population * tune.flights_per_candidate} "
        f"flights), {cma_s:.1f} s: J {float(j0):.6g} -> {j_cma:.6g}"
    )
    _, j_gd, evals, done, gd_s = descend(u0, cma_s, None)
    print(
        f"  gradient descent from the start, same wall time ({gd_s:.1f} s, {done} steps, {evals} "
        f"evaluations): J {float(j0):.6g} -> {j_gd:.6g}"
    )
    _, j_ref, evals, done, ref_s = descend(u_cma, None, steps)
    print(
        f"  gradient refinement of CMA-ES's best, {done} steps ({evals} evaluations, {ref_s:.1f} s): "
        f"J {j_cma:.6g} -> {j_ref:.6g} ({100 * (1 - j_ref / j_cma):.2f}% lower)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--law", default="both", choices=["pid", "mfsmc_state", "both"])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args()
    for law in ("pid", "mfsmc_state") if args.law == "both" else (args.law,):
        study(law, args.steps, args.duration)


if __name__ == "__main__":
    main()
