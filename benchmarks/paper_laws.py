"""The paper's laws under one distribution: P(unstable) and what drives it (docs/reliability.md).

    python benchmarks/paper_laws.py [--work out/paper_laws] [--json benchmarks/paper_laws.json]

``sweeps/estimate_mass.toml`` as shipped (10 s flights; mass, sensor noise level and rotor lag
uncertain, every flight its own noise), for ``pid``, ``mfsmc_state`` and ``mfsmc_input``:

* ``estimate`` by importance sampling at the command's defaults (seed 0);
* ``estimate --method crude --budget 20000 --target-cov 1e-9 --seed 1`` (the whole budget, other
  noise keys than the importance run's), the check; from its flights, the failure rate by bins of
  the mass and of the noise level, the causes, the altitude RMS of the flights that held;
* ``sensitivity --budget 12288`` (2048 rows, seed 0: the file's default) and, for the MFSMC laws,
  a replicate with ``--seed 1``; the indices of ``unstable`` and ``rms_z``.

Each run goes to its own folder under ``--work`` and is resumed from there when it exists (the
estimators replay their draws over the saved batches, a sensitivity design skips its saved chunks:
the numbers are those of an uninterrupted run), so an interrupted benchmark continues. About 15 min
of flights on the 2-core development machine. ``tests/test_estimate.py`` reads the stored JSON and
checks the claims docs/reliability.md makes of it.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "sweeps" / "estimate_mass.toml"
LAWS = ("pid", "mfsmc_state", "mfsmc_input")
CRUDE_FLIGHTS, CRUDE_SEED = 20000, 1
SENS_BUDGET = 12288  # 2048 rows x (3 + 3)
METRICS = ("unstable", "rms_z")
MASS_BINS = (0.75, 0.85, 0.9, 0.95, 1.0, 1.05, 1.25)
NOISE_BINS = (0.5, 0.8, 1.0, 1.25, 1.5, 2.0)
DIGEST_MODULES = (
    "mfsmc_jax.engine.estimate",
    "mfsmc_jax.engine.sensitivity",
    "mfsmc_jax.config.estimate",
    "mfsmc_jax.config.sensitivity",
)


def estimate(law: str, method: str, budget: int | None, target: float | None, seed: int, folder: Path):
    from mfsmc_jax.config.estimate import load_estimate
    from mfsmc_jax.engine import estimate as engine

    job = load_estimate(CONFIG, law, method, budget, target, seed, [])
    run = engine.run(job, folder, n_devices(), resume=folder.exists())
    assert run.estimate is not None, f"{law} {method}: interrupted"
    e = run.estimate
    row = {
        "method": method,
        "seed": seed,
        "p": e.p,
        "ci_low": e.ci_low,
        "ci_high": e.ci_high,
        "cov": e.cov if math.isfinite(e.cov) else None,
        "flights": e.flights,
        "info": {k: e.info[k] for k in ("ess", "failures", "degenerate", "proposal_mean") if k in e.info},
        "max_score": float(run.flights["score"].max()),
    }
    return row, run


def rates(flights: pd.DataFrame, path: str, edges: tuple[float, ...]) -> list[dict[str, Any]]:
    """The failure fraction of the flights in each bin ``[a, b)`` of ``path`` (the last closed)."""
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        v = flights[path]
        inside = (v >= a) & ((v < b) if b < edges[-1] else (v <= b))
        out.append(
            {"lo": a, "hi": b, "flights": int(inside.sum()), "failed": int(flights["failed"][inside].sum())}
        )
    return out


def crude_details(flights: pd.DataFrame) -> dict[str, Any]:
    failed = flights[flights["failed"].astype(bool)]
    held = flights[~flights["diverged"].astype(bool)]
    return {
        "failures": len(failed),
        "diverged": int(failed["diverged"].astype(bool).sum()),
        "causes": {str(k): int(v) for k, v in failed["cause"].value_counts().items()},
        "by_mass": rates(flights, "plant.mass_scale", MASS_BINS),
        "by_noise_level": rates(flights, "sensors.noise_scale", NOISE_BINS),
        "rms_z_held": {q: float(held["rms_z"].quantile(x)) for q, x in (("median", 0.5), ("p95", 0.95))},
    }


def sensitivity(law: str, seed: int, folder: Path) -> dict[str, Any]:
    from mfsmc_jax.config.sensitivity import load_sensitivity
    from mfsmc_jax.engine import sensitivity as engine

    sens = load_sensitivity(CONFIG, law, SENS_BUDGET, list(METRICS), seed)
    run = engine.run(sens, folder, resume=folder.exists(), n_devices=n_devices(), progress=False)
    assert run.sobol is not None, f"{law} sensitivity: interrupted"
    ab = run.flights[run.flights["block"].isin(["A", "B"])]
    return {
        "seed": seed,
        "rows": sens.n,
        "flights": sens.n_flights,
        "ab_flights": len(ab),
        "ab_unstable": int((ab["status"] == "unstable").sum()),
        "indices": run.sobol.table.to_dict("records"),
        "notes": run.sobol.notes,
    }


def n_devices() -> int:
    import jax

    return len(jax.local_devices())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "paper_laws", help="the runs' folders")
    ap.add_argument("--json", type=Path, default=Path(__file__).with_suffix(".json"))
    args = ap.parse_args()

    from mfsmc_jax.config.estimate import load_estimate
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.runtime import enable_compilation_cache

    parallel.use_cpu_devices()
    enable_compilation_cache()
    job = load_estimate(CONFIG, "pid")
    record: dict[str, Any] = {
        "config": str(CONFIG.relative_to(ROOT)),
        "duration": job.sweep.raw["scenario"]["duration"],
        "distribution": {
            a.path: {"dist": a.dist, "args": list(a.args), "min": a.lo, "max": a.hi} for a in job.sweep.random
        },
        "event": job.event.describe(),
        "laws": {},
    }
    for law in LAWS:
        started = time.perf_counter()
        imp, _ = estimate(law, "importance", None, None, 0, args.work / f"importance_{law}")
        crude, run = estimate(law, "crude", CRUDE_FLIGHTS, 1e-9, CRUDE_SEED, args.work / f"crude_{law}")
        crude["details"] = crude_details(run.flights)
        sens = [sensitivity(law, 0, args.work / f"sensitivity_{law}")]
        if law != "pid":
            sens.append(sensitivity(law, 1, args.work / f"sensitivity_seed1_{law}"))
        record["laws"][law] = {"importance": imp, "crude": crude, "sensitivity": sens}
        print(
            f"{law}: importance {imp['p']:.3g} [{imp['ci_low']:.3g}, {imp['ci_high']:.3g}] in {imp['flights']}; "
            f"crude {crude['p']:.3g} [{crude['ci_low']:.3g}, {crude['ci_high']:.3g}] in {crude['flights']}; "
            f"{time.perf_counter() - started:.0f} s",
            flush=True,
        )
    from mfsmc_jax.runtime import build_stamp

    # the sources behind the numbers (tests/test_paper_laws.py compares the digest with its build)
    record["build"] = build_stamp(DIGEST_MODULES, ("benchmarks/paper_laws.py",))
    args.json.write_text(json.dumps(record, indent=1, default=_plain) + "\n")
    print(f"wrote {args.json}")


def _plain(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x))


if __name__ == "__main__":
    main()
