"""Which closed-loop pole pair carries the PID's roll tail on the default flight.

    python benchmarks/roll_tail.py [--duration 30] [--start 9] [--out benchmarks/roll_tail.json]

Flies the default scenario with the default PID for ``--duration`` s (seed 0, the default
trajectory, every reference constant from 8.5 s on), takes the roll channel's loop modes from
``mfsmc_jax.analysis.linear`` (the two slowest complex pairs), and fits the true roll error after
``--start`` s by linear least squares on fixed exponentials: a constant plus each pair's
``e^{a t} cos(w t)``, ``e^{a t} sin(w t)``, both pairs together and each alone. The pair whose
fit alone leaves the small residual carries the tail; the constant is the offset it decays to
(the paper's -cf_tau b). Also prints the tail's value at 10 s, its mean and RMS over 8.5-10 s and
its value at the end. Writes the numbers to ``--out`` (docs/results.md and docs/robustness.md
quote them).
"""

from __future__ import annotations

import argparse
import json

import jax
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--start", type=float, default=9.0)
    ap.add_argument("--out", default="benchmarks/roll_tail.json")
    a = ap.parse_args()

    import mfsmc_jax
    from mfsmc_jax.analysis.linear import linearise

    params, config = mfsmc_jax.load_scenario(None, [f"duration={a.duration}"])
    lin = linearise(params, config, batched=False)
    s = np.log(lin.modes(0)[1].loop.astype(complex)) / (lin.period * lin.dt)
    slow = sorted((v for v in s if v.imag > 1e-6 and abs(v) < 3.0), key=lambda v: -v.real)[:2]
    flight = mfsmc_jax.simulate_jit(params, jax.random.key(0), config, trace_every=4)
    tr = mfsmc_jax.trace_columns(flight.trace)
    t = np.asarray(tr["t"], float)
    e = np.asarray(tr["phi"], float) - np.asarray(tr["phi_ref"], float)
    sel = t >= a.start
    x, y = t[sel] - a.start, e[sel]
    cols = [np.ones_like(x)]
    for v in slow:
        cols += [np.exp(v.real * x) * np.cos(v.imag * x), np.exp(v.real * x) * np.sin(v.imag * x)]
    M = np.stack(cols, 1)

    def fit(idx):
        c, *_ = np.linalg.lstsq(M[:, idx], y, rcond=None)
        return c, float(np.sqrt(np.mean((y - M[:, idx] @ c) ** 2)))

    c, res = fit(list(range(M.shape[1])))
    win = (t >= 8.5) & (t <= 10.0)
    out = {
        "pairs": [[float(v.real), float(v.imag)] for v in slow],
        "amplitude_each": [float(np.hypot(c[1 + 2 * i], c[2 + 2 * i])) for i in range(len(slow))],
        "constant": float(c[0]),
        "residual_rms_both": res,
        "residual_rms_alone": [fit([0, 1 + 2 * i, 2 + 2 * i])[1] for i in range(len(slow))],
        "tail_rms": float(np.std(y)),
        "phi_at_10": float(np.interp(10.0, t, e)),
        "phi_mean_8.5_10": float(e[win].mean()),
        "phi_rms_8.5_10": float(np.sqrt(np.mean(e[win] ** 2))),
        "phi_at_end": float(e[-1]),
    }
    print(json.dumps(out, indent=1))
    with open(a.out, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
