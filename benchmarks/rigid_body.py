"""The exact rigid body (``SimConfig.kinematics = "rigid_body"``): agreement, the paper's model's
error, cost per tick and what it changes in the default flights.

    python benchmarks/rigid_body.py [--write] [--batch 1024] [--repeats 5] [--seeds 16]

1. Agreement (``tests/rigid_body_reference.py``): for each vehicle (the AR.Drone 2.0 with our
   constants; RotorPy's Crazyflie and Hummingbird files through ``from_rotorpy``) and manoeuvre
   (single-axis steps, combined roll/pitch/yaw doublets at 0.1 and 0.35 rad, and constant
   combined moments as in ``tests/test_rotorpy_reference.py``), drag off: the largest absolute
   difference per state of our ``rigid_body`` (RK4 at 400 Hz, float64; and float32, the
   kernels' precision) against the scipy rotation-matrix integration and against RotorPy's
   ``Multirotor``, of RotorPy against scipy, and of the paper's ``euler_rates`` model against
   scipy, with its error relative to each angle's response (largest error / largest angle).
2. Cost: the flight kernel (``parallel._run_flights``, one device, as
   ``benchmarks/plugin_cost.py``) of pid and mfsmc_state with each kinematics, compiled once,
   calls alternated, best of ``--repeats``: microseconds per closed-loop tick of the batch and the
   ratio to ``euler_rates`` of the same law in the same run (of the best times, and the median of
   each round's ratio; and XLA's cost analysis of the two kernels, flops and bytes); and the digests of the default
   kernels' lowered programs (equal to the previous build's: the default is not slowed).
3. The default flights (10 s, ``--seeds`` noise seeds, the same keys for both models): mean true
   RMS per DOF of pid, mfsmc_input and mfsmc_state under each model.

``--write`` stores everything in ``benchmarks/rigid_body.json`` (read by
``tests/test_rigid_body.py``); docs/model.md §1.1 quotes it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
OUT = Path(__file__).with_suffix(".json")
KINEMATICS = ("euler_rates", "rigid_body")


def agreement() -> list[dict]:
    import rigid_body_reference as rb

    extra = {f"combined_constant_{a}": rb.Manoeuvre(a, (1.0,), ((0.0, 2.0, 2.0, 2.0),)) for a in (0.1, 0.35)}
    rows = []
    for vehicle, (p, qp) in rb.vehicles().items():
        for name, man in {**rb.MANOEUVRES, **extra}.items():
            T = rb.thrust_schedule(man, p)
            ref = rb.scipy_rigid_body(T, qp)
            rotorpy = rb.rotorpy_flight(T, qp)
            rigid = rb.ours(T, p, "rigid_body")
            paper = rb.ours(T, p, "euler_rates")
            size = rb.response_sizes(ref)
            err = rb.max_errors(paper, ref)
            row = {
                "vehicle": vehicle,
                "manoeuvre": name,
                "rigid_vs_scipy": rb.max_errors(rigid, ref),
                "rigid_vs_rotorpy": rb.max_errors(rigid, rotorpy),
                "rotorpy_vs_scipy": rb.max_errors(rotorpy, ref),
                "rigid_float32_vs_scipy": rb.max_errors(rb.ours(T, p, "rigid_body", x64=False), ref),
                "euler_rates_vs_scipy": err,
                "euler_rates_relative": {  # None: the angle does not move (below 1 mrad)
                    k: err[k] / size[k] if size[k] >= 1e-3 else None for k in ("phi", "theta", "psi")
                },
                "response": size,
                "final_angles": [float(v) for v in ref["euler"][-1]],
            }
            rows.append(row)
            worst = {
                k: max(v.values()) for k, v in row.items() if k.endswith("scipy") or k.endswith("rotorpy")
            }
            rel = row["euler_rates_relative"]
            print(
                f"{vehicle:12s} {name:22s} "
                + " ".join(f"{k} {v:.1e}" for k, v in worst.items())
                + " | euler_rates relative "
                + " ".join(f"{k} {'-' if v is None else f'{v:.3f}'}" for k, v in rel.items()),
                flush=True,
            )
    return rows


def cost(batch: int, duration: float, repeats: int) -> dict:
    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.streams import NOISE, Stream

    root = np.asarray(Stream(0, NOISE).root_data())
    ids = np.arange(batch, dtype=np.int32)
    params = jax.tree.map(lambda x: np.full((batch,), x, np.float32), mj.default_params())
    kernels, digests, xla = {}, {}, {}
    for law in ("pid", "mfsmc_state"):
        for kin in KINEMATICS:
            cfg = mj.SimConfig(controller=law, duration=duration, kinematics=kin)
            low = jax.jit(lambda p, i, r, cfg=cfg: parallel._run_flights(p, i, r, cfg)).lower(
                params, ids, root
            )
            if kin == "euler_rates":
                digests[law] = hashlib.sha256(low.as_text().encode()).hexdigest()[:16]
            t0 = time.perf_counter()
            compiled = low.compile(compiler_options=parallel.compiler_options())
            jax.block_until_ready(compiled(params, ids, root))
            kernels[law, kin] = (compiled, time.perf_counter() - t0, cfg.n_ticks)
            ca = compiled.cost_analysis()
            ca = ca[0] if isinstance(ca, list) else ca
            xla[law, kin] = {
                k: float(ca[k]) for k in ("flops", "bytes accessed", "transcendentals") if k in ca
            }
    runs: dict = {k: [] for k in kernels}
    for _ in range(repeats):
        for k, (compiled, _, _) in kernels.items():
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(params, ids, root))
            runs[k].append(time.perf_counter() - t0)
    out = {
        "batch": batch,
        "duration": duration,
        "repeats": repeats,
        "device": str(jax.devices()[0]),
        "laws": {},
    }
    print(f"batch {batch}, {duration:g} s flights, one device, best of {repeats}")
    print(f"{'law':>12} {'kinematics':>12} {'compile [s]':>11} {'us/tick':>8} {'ratio':>6} {'paired':>7}")
    for law in ("pid", "mfsmc_state"):
        base = min(runs[law, "euler_rates"]) / kernels[law, "euler_rates"][2]
        out["laws"][law] = {"program_digest_euler_rates": digests[law]}
        for kin in KINEMATICS:
            per_tick = min(runs[law, kin]) / kernels[law, kin][2]
            # the ratio of each round's pair of calls (adjacent in time), its median: robust to the
            # load of a shared machine drifting between rounds
            paired = float(np.median(np.array(runs[law, kin]) / np.array(runs[law, "euler_rates"])))
            out["laws"][law][kin] = {
                "compile_s": kernels[law, kin][1],
                "us_per_tick": 1e6 * per_tick,
                "ratio": per_tick / base,
                "paired_ratio_median": paired,
                # XLA's own count of the kernel (deterministic, unlike the times): ratio to euler_rates
                "xla_cost_ratio": {k: v / xla[law, "euler_rates"][k] for k, v in xla[law, kin].items()},
            }
            print(
                f"{law:>12} {kin:>12} {kernels[law, kin][1]:>11.1f} {1e6 * per_tick:>8.1f} {per_tick / base:>6.2f}"
                f" {paired:>7.2f}"
            )
        print(f"{law}: euler_rates program digest {digests[law]} (batch {batch})")
        print(f"{law}: XLA cost rigid_body / euler_rates {out['laws'][law]['rigid_body']['xla_cost_ratio']}")
    return out


def default_flights(seeds: int) -> dict:
    """Mean true RMS per DOF: the three laws with the estimator, pid and mfsmc_state also with
    perfect state feedback (``feedback = "true"``, which separates the plant's dynamics from what
    the gyro's body rates do to the estimator)."""
    import dataclasses

    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.flight import closed_loop

    params = jax.tree.map(lambda x: np.full((seeds,), x, np.float32), mj.default_params())
    keys = jax.random.split(jax.random.key(0), seeds)
    out = {}
    cases = [(law, "estimated") for law in ("pid", "mfsmc_input", "mfsmc_state")]
    cases += [("pid", "true"), ("mfsmc_state", "true")]
    for law, feedback in cases:
        name = law if feedback == "estimated" else f"{law}, feedback true"
        out[name] = {}
        for kin in KINEMATICS:
            cfg = dataclasses.replace(mj.SimConfig(controller=law, feedback=feedback), kinematics=kin)
            m = closed_loop.simulate_batch(params, keys, cfg)
            row = {
                f"rms_{d}": float(np.mean(np.asarray(getattr(m, f"rms_{d}"))))
                for d in ("z", "phi", "theta", "psi")
            }
            row["diverged"] = int(np.sum(np.asarray(m.diverged)))
            out[name][kin] = row
            print(f"{name:>26} {kin:>12} " + " ".join(f"{k} {v:.4f}" for k, v in row.items()), flush=True)
    return {
        "seeds": seeds,
        "duration": 10.0,
        "keys": "jax.random.split(jax.random.key(0), seeds)",
        "laws": out,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument(
        "--parts",
        default="agreement,cost,default_flights",
        help="which parts to run (with --write: replaced in the JSON)",
    )
    args = ap.parse_args()
    import jax

    import mfsmc_jax

    result = json.loads(OUT.read_text(encoding="utf-8")) if OUT.exists() else {}
    result.update(mfsmc_jax=mfsmc_jax.__version__, jax=jax.__version__)
    parts = {
        "agreement": agreement,
        "cost": lambda: cost(args.batch, args.duration, args.repeats),
        "default_flights": lambda: default_flights(args.seeds),
    }
    for name in args.parts.split(","):
        result[name] = parts[name]()
    if args.write:
        OUT.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
