"""The default estimator on its simulator tuning cases (docs/reliability.md, "On the simulator's
tuning case"): ``sweeps/estimate_mass.toml`` with 3 s flights, ``mfsmc_state``, ``--method
mixture`` (the file's own ``[estimate]`` table names another method), the ``rare`` case with the
mass ``normal(1, 0.05)`` (truth 1.61e-4 from 2 x 10^6 crude flights) at budget 20,000 and the
``nominal`` case (5.35e-3 from 20,000 crude flights) at 5,000, seeds 0-4 and 0-1. Appends one row
per run to ``benchmarks/rare_mixture_sim.json`` under ``--version`` (earlier versions are kept).

    python benchmarks/rare_mixture_sim.py --version "the default (levels' components, ESS 200)" --work /tmp/sim
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RARE = "sweep.random.plant.mass_scale={ normal = [1.0, 0.05], min = 0.75, max = 1.25 }"
CASES = {"rare": (20000, (0, 1, 2, 3, 4), [RARE]), "nominal": (5000, (0, 1), [])}


def cli() -> list[str]:
    exe = Path(sys.executable).with_name("mfsmc-jax")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "mfsmc_jax.cli"]


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--version", required=True)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "rare_mixture_sim.json")
    args = ap.parse_args()
    record = json.loads(args.out.read_text())
    for case in args.cases:
        budget, seeds, sets = CASES[case]
        for seed in seeds:
            folder = args.work / f"{case}_seed{seed}"
            cmd = [*cli(), "estimate", str(ROOT / "sweeps" / "estimate_mass.toml"), "--controller"]
            cmd += ["mfsmc_state", "--method", "mixture", "--budget", str(budget), "--seed", str(seed)]
            cmd += ["--out", str(folder), "--quiet", "--set", "duration=3"]
            for s in sets:
                cmd += ["--set", s]
            if folder.exists() and any(folder.iterdir()):
                cmd.append("--resume")
            rc = subprocess.call(cmd)
            est = json.loads((folder / "estimate.json").read_text())
            build = json.loads((folder / "manifest.json").read_text())["build"]
            row = {
                "case": case,
                "version": args.version,
                "seed": seed,
                "budget": budget,
                "p": est["p_fail"],
                "ci_low": est["ci_low"],
                "ci_high": est["ci_high"],
                "cov": est.get("cov"),
                "flights": est["flights"],
                "ess": est.get("details", {}).get("ess", est.get("ess")),
                "failures": est.get("details", {}).get("failures", est.get("failures")),
                "trustworthy": est.get("trustworthy"),
                "reasons": est.get("reasons"),
                "exit": rc,
                "build": build,
            }
            truth = record["truth"][case]
            print(
                f"{case} seed {seed}: exit {rc}, p {row['p']:.3g} [{row['ci_low']:.3g}, {row['ci_high']:.3g}], "
                f"{row['flights']} flights, covers {row['ci_low'] <= truth['p'] <= row['ci_high']}",
                flush=True,
            )
            record["rows"] = [
                r
                for r in record["rows"]
                if (r["case"], r["version"], r["seed"]) != (case, args.version, seed)
            ] + [row]
            args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
