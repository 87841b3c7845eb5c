"""Every control law under the paper's simulation conditions, over many noise seeds.

Usage::

    python benchmarks/paper_conditions.py [--seeds N] [--duration S] [--seed SEED]

Conditions: :func:`mfsmc_jax.default_params` (AR.Drone 2.0, 0.25 s rotor lag, 3 ms input delay,
noisy sensors with 0.01 rad/s gyro bias, the paper's estimator, the documented default
trajectory) and ``SimConfig(controller=law)`` (400 Hz, estimated feedback). Flight k of every law
uses the same noise key (common random numbers). Prints Markdown tables:

1. every law: RMS of the true tracking errors (the paper's metric), final errors (the steady
   attitude offsets the paper discusses: every angle reference is constant from 8.5 s on),
   divergences and the chattering index of U2 (total variation of the roll moment per second);
   the PID twice: its default (loop-shaped) gains and the first release's pole placement
   (``pid (pole placement)``, ``controllers.pid_design.pole_placement_pid``);
2. the same with zero gyro bias, for the MFSMC laws and the PID (paper 4.3: the PID's offset is
   the bias times the filter tau; the MFSMC offsets do not vanish without bias);
3. a scan of the sliding-surface slope lam of the state-based MFSMC (paper: lam = 2 marginally
   stable with unacceptable oscillations, larger lam unstable), with the oscillation index of
   phi over the last ``metrics.final_window`` seconds (:mod:`mfsmc_jax.flight.metrics`).

Statistics are mean ± standard deviation over the flights that did not diverge (a diverged
flight's metrics cover only the ticks before divergence); "diverged" counts the others. Each law
compiles once: all its variants run in one ``simulate_batch`` call.
"""

from __future__ import annotations

import argparse
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax import SimConfig, default_params, simulate_batch
from mfsmc_jax.controllers import LAWS
from mfsmc_jax.controllers.pid_design import pole_placement_pid

ZERO_BIAS_LAWS = ("pid", "mfsmc_input", "mfsmc_state")
LAM_SCAN_LAW = "mfsmc_state"
LAMBDAS = (0.5, 1.0, 2.0, 3.0, 4.0)


def zero_bias(p):
    s = p.sensors._replace(gyro_bias_phi=0.0, gyro_bias_theta=0.0, gyro_bias_psi=0.0)
    return p._replace(sensors=s)


def with_lam(p, lam: float):
    return p._replace(mfsmc=p.mfsmc._replace(lam=lam))


def variants(law: str) -> list[tuple[str, object]]:
    """(label, params) of every variant this law runs under the same static config."""
    p = default_params()
    out = [("paper", p)]
    if law in ZERO_BIAS_LAWS:
        out.append(("zero bias", zero_bias(p)))
    if law == "pid":
        pp = p._replace(pid=pole_placement_pid(p.model))
        out += [("pole placement", pp), ("pole placement, zero bias", zero_bias(pp))]
    if law == LAM_SCAN_LAW:
        out += [(f"lam={lam:g}", with_lam(p, lam)) for lam in LAMBDAS]
    return out


def run_law(law: str, keys, duration: float):
    """Metrics of every variant of ``law`` (dict label -> FlightMetrics of NumPy arrays)."""
    n = keys.shape[0]
    labelled = variants(law)
    flights = [p for _, p in labelled for _ in range(n)]
    batch = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]), *flights)
    all_keys = jnp.concatenate([keys] * len(labelled))
    m = simulate_batch(batch, all_keys, SimConfig(controller=law, duration=duration))
    m = jax.tree.map(np.asarray, jax.block_until_ready(m))
    return {
        label: jax.tree.map(lambda v, i=i: v[i * n : (i + 1) * n], m) for i, (label, _) in enumerate(labelled)
    }


def stat(values, ok, digits: int = 4) -> str:
    v = np.asarray(values, np.float64)[ok]
    if v.size == 0:
        return "—"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def fmt_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=32, help="noise seeds per law and variant")
    ap.add_argument("--duration", type=float, default=10.0, help="flight length [s]")
    ap.add_argument("--seed", type=int, default=0, help="root PRNG seed")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.duration <= 0:
        ap.error("--seeds must be >= 1 and --duration > 0")

    keys = jax.random.split(jax.random.key(args.seed), args.seeds)
    results, timing = {}, {}
    for law in LAWS:
        t0 = time.perf_counter()
        results[law] = run_law(law, keys, args.duration)
        timing[law] = time.perf_counter() - t0

    n = args.seeds
    print(
        f"Paper conditions (default_params), {n} noise seeds, {args.duration:g} s flights, "
        f"root seed {args.seed}; jax {jax.__version__} on {jax.devices()[0].platform} "
        f"({platform.machine()}). Mean ± std over the flights that did not diverge.\n"
    )

    second = {"paper": "pole placement", "zero bias": "pole placement, zero bias"}

    def law_rows(label: str, laws) -> list[list[str]]:
        rows = []
        for law in laws:
            rows.append(row(law, results[law][label]))
            if law == "pid":
                rows.append(row("pid (pole placement)", results[law][second[label]]))
        return rows

    def row(name: str, m) -> list[str]:
        ok = ~m.diverged
        return (
            [name]
            + [stat(getattr(m, f"rms_{d}"), ok) for d in ("z", "phi", "theta", "psi")]
            + [stat(getattr(m, f"final_{d}"), ok) for d in ("phi", "theta", "psi")]
            + [f"{int(m.diverged.sum())}/{n}", stat(m.chatter_U2, ok, 5)]
        )

    header = [
        "law",
        "RMS z [m]",
        "RMS φ [rad]",
        "RMS θ [rad]",
        "RMS ψ [rad]",
        "final φ [rad]",
        "final θ [rad]",
        "final ψ [rad]",
        "diverged",
        "chatter U2 [N m/s]",
    ]
    print("### All laws, paper conditions\n")
    print(fmt_table(header, law_rows("paper", LAWS)))
    print("\n### Zero gyro bias (otherwise paper conditions)\n")
    print(fmt_table(header, law_rows("zero bias", ZERO_BIAS_LAWS)))

    print(f"\n### Sliding-surface slope lam, {LAM_SCAN_LAW}, paper conditions\n")
    rows = []
    for lam in LAMBDAS:
        m = results[LAM_SCAN_LAW][f"lam={lam:g}"]
        ok = ~m.diverged
        t_fail = m.t_fail[m.diverged]
        rows.append(
            [f"{lam:g}"]
            + [stat(getattr(m, f"rms_{d}"), ok) for d in ("z", "phi", "theta", "psi")]
            + [stat(m.osc_z, ok), stat(m.osc_phi, ok)]
            + [f"{np.max(m.max_z):.3f}", f"{np.max(m.max_phi):.3f}"]
            + [f"{int(m.diverged.sum())}/{n}", f"{np.median(t_fail):.2f}" if t_fail.size else "—"]
        )
    lam_header = [
        "lam [1/s]",
        "RMS z [m]",
        "RMS φ [rad]",
        "RMS θ [rad]",
        "RMS ψ [rad]",
        "osc z [m/s]",
        "osc φ [rad/s]",
        "max abs z err [m]",
        "max abs φ err [rad]",
        "diverged",
        "median t_fail [s]",
    ]
    print(fmt_table(lam_header, rows))
    print(
        "\nosc: excess total variation of the true error over the last "
        f"{default_params().metrics.final_window:g} s per second (0 for a monotone settle); "
        "max: over all flights, up to divergence (a flight diverges when |z err| > "
        f"{default_params().metrics.z_error_limit:g} m or a tilt exceeds "
        f"{default_params().metrics.tilt_limit:g} rad)."
    )
    total = sum(timing.values())
    per_law = ", ".join(f"{law} {t:.1f}" for law, t in timing.items())
    print(f"\nWall time {total:.1f} s (compile + run, per law: {per_law}).")


if __name__ == "__main__":
    main()
