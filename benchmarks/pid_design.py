"""The PID designs compared: margins on the design model, and the default flight.

    python benchmarks/pid_design.py [--no-flight] [--seed 0] [--duration 10]

Designs (``mfsmc_jax.controllers.pid_design``):

* ``pole_placement``: the first release's default (four poles at -1/(4 tau_hat), derivative of the
  estimate, no set-point weight);
* ``loop_shaped``: the default (``params.DEFAULT_PID``): derivative on the estimate, set-point
  weight 1;
* ``loop_shaped, same gains, gyro D``: those gains with the attitude derivatives from the gyro
  (``measured_rate = 1``), not redesigned;
* ``loop_shaped for gyro D, 8 s``: designed for the gyro derivative (no design meets the targets
  with a 5 s bound; 8 s is the first tried that is met).

Prints the margins of each design per channel on the design model (the independent check is
tests/test_pid_design.py), then flies the default scenario (``default_params()`` and
``SimConfig(duration=...)``, the default trajectory) once with each on the same noise
(``jax.random.key(seed)``): true RMS errors, final errors, the true and estimated angles minus
their references averaged over the last ``metrics.final_window`` (1.5 s), against the paper's
Fig. 1 offset ``-cf_tau * b`` (gyro bias b, complementary-filter constant cf_tau).
"""

from __future__ import annotations

import argparse
import time


def designs(p):
    from mfsmc_jax.controllers import pid_design as D

    t0 = time.perf_counter()
    shaped = D.loop_shaped_design(p)
    print(f"loop-shaped design: {time.perf_counter() - t0:.1f} s, targets {shaped.targets}")
    gyro = {"phi": 1.0, "theta": 1.0, "psi": 1.0}
    same = shaped.pid._replace(**{a: getattr(shaped.pid, a)._replace(measured_rate=1.0) for a in gyro})
    slow = D.loop_shaped_design(p, measured_rate=gyro, max_time_constant=8.0)
    pp = D.pole_placement_pid(p.model)
    return {
        "pole_placement": (pp, D.design_margins(p, pp)),
        "loop_shaped": (shaped.pid, shaped.margins),
        "loop_shaped, same gains, gyro D": (same, D.design_margins(p, same)),
        "loop_shaped for gyro D, 8 s": (slow.pid, slow.margins),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--no-flight", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()

    from mfsmc_jax.controllers.pid_design import CHANNELS
    from mfsmc_jax.params import default_params

    p = default_params()
    table = designs(p)
    print(
        f"{'channel':8} {'design':32} {'kp':>10} {'ki':>10} {'kd':>10} {'w':>3} {'PM deg':>7} {'wc rad/s':>8}"
        f" {'GM+ dB':>7} {'GM- dB':>7} {'tau_max s':>9} {'Ms':>5}"
    )
    for name in CHANNELS:
        for label, (gains, m) in table.items():
            g, mm = getattr(gains, name), m[name]
            print(
                f"{name:8} {label:32} {g.kp:10.4g} {g.ki:10.4g} {g.kd:10.4g} {g.measured_rate:3.0f}"
                f" {mm.phase_margin:7.1f} {mm.crossover:8.2f} {mm.gain_margin_db:7.1f}"
                f" {mm.gain_margin_low_db:7.1f} {mm.slowest_time_constant:9.1f} {mm.peak_sensitivity:5.2f}"
            )
    if args.no_flight:
        return

    import jax
    import numpy as np

    from mfsmc_jax import simulate_jit
    from mfsmc_jax.params import SimConfig

    cfg = SimConfig(duration=args.duration)
    offset = {
        a: -p.estimator.cf_tau * getattr(p.sensors, f"gyro_bias_{a}") * p.sensors.gyro_bias_scale
        for a in ("phi", "theta", "psi")
    }
    print(f"\ndefault flight ({cfg.duration:g} s), seed {args.seed}; -cf_tau*b = {offset}")
    for label, (gains, _) in table.items():
        res = simulate_jit(p._replace(pid=gains), jax.random.key(args.seed), cfg, 4)
        m = jax.tree.map(float, res.metrics)
        tr = res.trace
        assert tr is not None
        t = np.asarray(tr.t)
        last = t >= cfg.duration - p.metrics.final_window

        def settle(source):
            return " ".join(
                f"{a} {float(np.mean(np.asarray(getattr(source, a))[last] - np.asarray(tr.ref[i + 1])[last])):+.4f}"
                for i, a in enumerate(("phi", "theta", "psi"))
            )

        print(
            f"{label:32} rms z {m.rms_z:.4f} phi {m.rms_phi:.4f} theta {m.rms_theta:.4f} psi {m.rms_psi:.4f}"
            f" | final z {m.final_z:+.4f} phi {m.final_phi:+.4f} theta {m.final_theta:+.4f} psi {m.final_psi:+.4f}"
            f" | last {p.metrics.final_window} s mean, true-ref {settle(tr.plant)}, est-ref {settle(tr.est)}"
            f" | sat {m.sat_frac:.3f}"
        )


if __name__ == "__main__":
    main()
