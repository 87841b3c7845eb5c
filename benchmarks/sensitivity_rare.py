"""Which inputs drive a rare failure, in a few thousand flights (issue 32 item 6): ``mfsmc-jax
sensitivity`` with an estimate's failures (``--failures``) at p near 3e-3.

    nice -n 10 python benchmarks/sensitivity_rare.py [--root out/sens_rare] [--json benchmarks/sensitivity_rare.json]

The distribution: ``sweeps/estimate_mass.toml`` with the mass normal(1, 0.05) and the sensor noise
lognormal(-0.3, 0.25) (``--set``; p about 3e-3 by a reweighted crude look; not a held-out case of
``sweeps/holdout/``), ``mfsmc_state``, 10 s flights. Two commands, each resumed from its folder:

1. ``mfsmc-jax estimate`` with its defaults (seed 0): the failures, importance-weighted;
2. ``mfsmc-jax sensitivity`` at its default design (256 rows x 6 = 1,536 flights, seed 0) with
   ``--failures`` the estimate's folder: the Sobol' indices (indicator and score, with the
   unresolved ones flagged) and the regional sensitivity from the design's own A and B flights
   and from the estimate's failures.

Stores the estimate, the Sobol' rows of ``unstable`` and ``score`` and the regional table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
SETS = [
    "sweep.random.plant.mass_scale={ normal = [1.0, 0.05], min = 0.75, max = 1.25 }",
    "sweep.random.sensors.noise_scale={ lognormal = [-0.3, 0.25], min = 0.5, max = 2.0 }",
]
LAW = "mfsmc_state"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=ROOT / "out" / "sens_rare")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "sensitivity_rare.json")
    args = ap.parse_args()
    exe = str(Path(sys.executable).with_name("mfsmc-jax"))
    config = str(ROOT / "sweeps" / "estimate_mass.toml")
    est, sens = args.root / "estimate", args.root / "sensitivity"
    for folder, cmd in (
        (est, [exe, "estimate", config, "--controller", LAW, "--out", str(est), "--set", *SETS]),
        (
            sens,
            [exe, "sensitivity", config, "--controller", LAW, "--out", str(sens), "--failures", str(est)]
            + ["--set", *SETS],
        ),
    ):
        if folder.exists() and any(folder.iterdir()):
            if (folder / "estimate.json").exists() or (folder / "sobol.parquet").exists():
                continue
            cmd.append("--resume")
        print(" ".join(cmd), flush=True)
        rc = subprocess.call(cmd)
        if rc not in (0, 3):
            return rc
    estimate = json.loads((est / "estimate.json").read_text())
    sobol = pd.read_parquet(sens / "sobol.parquet")
    regional = pd.read_parquet(sens / "regional.parquet")
    manifest = json.loads((sens / "manifest.json").read_text())
    record = {
        "sets": SETS,
        "law": LAW,
        "estimate": {
            k: estimate.get(k) for k in ("method", "p_fail", "ci_low", "ci_high", "flights", "failures")
        },
        "sensitivity_flights": manifest["n_flights"],
        "counts": manifest.get("counts"),
        "sobol": sobol[sobol["metric"].isin(["unstable", "score"])].to_dict("records"),
        "regional": regional.to_dict("records"),
    }
    args.json.write_text(json.dumps(record, indent=1, default=float) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
