"""The altitude loop against a 15% hover-thrust mismatch: the default PID, the best PID the margins
allow, and how much better any PID within the margins can do (issue 22 item 7).

    python benchmarks/hover_thrust.py [--samples 20000] [--out benchmarks/hover_thrust.json]

Criteria: ``pid_design.HoverThrustCriteria`` (fixed before this was run). Measures, on the
default parameters:

* ``design``: the design model's hover-thrust errors (``pid_design.hover_thrust_errors``) and
  margins of the default altitude gains and of ``pid_design.HOVER_THRUST_Z``;
* ``grid``: ``pid_design.hover_thrust_search`` (the design's own parametrisation, 40 crossovers);
* ``random``: an independent random search, ``--samples`` PIDs with kp, ki, kd log-uniform in
  [0.05, 5] N/m, [0.01, 5] N/(m s), [0.1, 4] N s/m, kept when they meet the design's targets
  (45 deg, 6 dB both ways, slowest mode <= 5 s; ``margins_only``: without the mode bound): the
  smallest score J, peak and late error found;
* ``flown``: the simulator (``analysis.hover_thrust.flown_hover_thrust``: noise off, hover and
  the paper's trajectory, true mass 0.85 and 1.15 x nominal) for both gain sets.

docs/model.md §5.2 quotes the numbers; ``tests/test_hover_thrust.py`` reads the file.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def _random(p, n: int, seed: int, slow_bound: bool) -> dict:
    from mfsmc_jax.controllers import pid_design as D
    from mfsmc_jax.params import PIDAxis

    ch = D.channel_models(p)["z"]
    rng = np.random.default_rng(seed)
    kp = 10 ** rng.uniform(math.log10(0.05), math.log10(5.0), n)
    ki = 10 ** rng.uniform(-2.0, math.log10(5.0), n)
    kd = 10 ** rng.uniform(-1.0, math.log10(4.0), n)
    w = D._grid(ch)
    plant = D._plant_response(ch, w)[None, :]
    ok = np.zeros(n, bool)
    for i in range(0, n, 2000):
        sl = slice(i, i + 2000)
        L = D._pid_response(kp[sl, None], ki[sl, None], kd[sl, None], 0.01, 0.0, ch, w[None, :]) * plant
        c = D._crossings(L, w)
        ok[sl] = (c.pm >= math.radians(45.0)) & (c.gm_up >= 6.0) & (c.gm_low >= 6.0)
    rows = []
    for k in np.nonzero(ok)[0]:
        a = PIDAxis(float(kp[k]), float(ki[k]), float(kd[k]), 0.01, 1.0, 0.0)
        re = np.real(D.closed_loop_poles(ch, a))
        if np.all(re < 0) and (not slow_bound or np.max(-1.0 / re) <= 5.0):
            e = D.hover_thrust_errors(p, a)
            rows.append((e.score, max(e.peak), max(e.late), a.kp, a.ki, a.kd))
    r = np.array(rows)
    best = r[np.argmin(r[:, 0])]
    return {
        "samples": n,
        "meet_margins": int(ok.sum()),
        "meet_targets": len(r),
        "best_score": float(best[0]),
        "best_gains": {"kp": best[3], "ki": best[4], "kd": best[5]},
        "best_peak_late": [float(best[1]), float(best[2])],
        "min_peak": float(r[:, 1].min()),
        "min_late": float(r[:, 2].min()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--out", default="benchmarks/hover_thrust.json")
    a = ap.parse_args()

    from mfsmc_jax.analysis.hover_thrust import flown_hover_thrust
    from mfsmc_jax.controllers import pid_design as D
    from mfsmc_jax.params import default_params

    p = default_params()
    ch = D.channel_models(p)["z"]
    gains = {"default": p.pid.z, "hover_thrust": D.HOVER_THRUST_Z}
    out: dict = {"criteria": D.HoverThrustCriteria()._asdict(), "design": {}}
    for name, g in gains.items():
        e, m = D.hover_thrust_errors(p, g), D.margins(ch, g)
        out["design"][name] = {
            "gains": {"kp": g.kp, "ki": g.ki, "kd": g.kd, "Ti": g.kp / g.ki},
            "errors": e._asdict(),
            "margins": m._asdict(),
            "delay_margin": math.radians(m.phase_margin) / m.crossover,
        }
    t0 = time.perf_counter()
    s = D.hover_thrust_search(p)
    out["grid"] = {
        "best": s.best._asdict(),
        "score": s.errors.score,
        "candidates": s.candidates,
        "best_peak": s.best_peak,
        "best_late": s.best_late,
        "seconds": time.perf_counter() - t0,
    }
    out["random"] = _random(p, a.samples, 1, True)
    out["random_margins_only"] = _random(p, a.samples // 4, 2, False)
    flown = flown_hover_thrust(p, gains)
    out["flown"] = {f"{label}/{kind}/{scale:g}": v._asdict() for (label, kind, scale), v in flown.items()}
    with open(a.out, "w") as f:
        json.dump(out, f, indent=1, default=float)
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
