"""Today's pole-placement PID against the loop-shaped PID (mfsmc_jax.analysis.pid_design).

    python benchmarks/pid_design.py [--no-flight] [--seed 0]

Prints the margins of both designs per channel on the design model (the independent check is
tests/test_pid_design.py), then flies the default scenario (sweeps/default.toml conditions,
``default_params()`` and ``SimConfig()``) once with each set of gains on the same noise
(``jax.random.key(seed)``): true RMS errors, final errors, and the true phi, theta and psi minus
their references averaged over the last ``metrics.final_window`` (1.5 s), against the paper's
Fig. 1 offset ``-cf_tau * b`` (gyro bias b, complementary-filter constant cf_tau).
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--no-flight", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from mfsmc_jax.analysis import pid_design as D
    from mfsmc_jax.params import default_params

    p = default_params()
    t0 = time.perf_counter()
    design = D.loop_shaped_design(p)
    print(f"loop_shaped_design: {time.perf_counter() - t0:.1f} s, targets {design.targets}")
    old = D.design_margins(p)
    print(
        f"{'channel':8} {'design':13} {'kp':>10} {'ki':>10} {'kd':>10} {'PM deg':>7} {'wc rad/s':>8}"
        f" {'GM+ dB':>7} {'GM- dB':>7} {'tau_max s':>9} {'Ms':>5}"
    )
    for name in D.CHANNELS:
        for label, gains, m in (("pole_place", p.pid, old), ("loop_shaped", design.pid, design.margins)):
            g, mm = getattr(gains, name), m[name]
            print(
                f"{name:8} {label:13} {g.kp:10.4g} {g.ki:10.4g} {g.kd:10.4g} {mm.phase_margin:7.1f}"
                f" {mm.crossover:8.2f} {mm.gain_margin_db:7.1f} {mm.gain_margin_low_db:7.1f}"
                f" {mm.slowest_time_constant:9.1f} {mm.peak_sensitivity:5.2f}"
            )
    if args.no_flight:
        return

    import jax
    import numpy as np

    from mfsmc_jax import simulate_jit
    from mfsmc_jax.params import SimConfig

    cfg = SimConfig()
    every = 4
    offset = {
        a: -p.estimator.cf_tau * getattr(p.sensors, f"gyro_bias_{a}") * p.sensors.gyro_bias_scale
        for a in ("phi", "theta", "psi")
    }
    print(f"\ndefault flight, seed {args.seed}; -cf_tau*b = {offset}")
    for label, gains in (("pole_place", p.pid), ("loop_shaped", design.pid)):
        t0 = time.perf_counter()
        res = simulate_jit(p._replace(pid=gains), jax.random.key(args.seed), cfg, every)
        m = jax.tree.map(float, res.metrics)
        tr = res.trace
        assert tr is not None
        t = np.asarray(tr.t)
        last = t >= cfg.duration - p.metrics.final_window
        settle = {
            a: float(np.mean(np.asarray(getattr(tr.plant, a))[last] - np.asarray(tr.ref[i + 1])[last]))
            for i, a in enumerate(("phi", "theta", "psi"))
        }
        print(
            f"{label:12} ({time.perf_counter() - t0:.0f} s) rms z {m.rms_z:.4f} phi {m.rms_phi:.4f}"
            f" theta {m.rms_theta:.4f} psi {m.rms_psi:.4f} | final z {m.final_z:+.4f} phi {m.final_phi:+.4f}"
            f" theta {m.final_theta:+.4f} psi {m.final_psi:+.4f} | last {p.metrics.final_window} s mean"
            f" true-ref phi {settle['phi']:+.4f} theta {settle['theta']:+.4f} psi {settle['psi']:+.4f}"
            f" | sat {m.sat_frac:.3f}"
        )


if __name__ == "__main__":
    main()
