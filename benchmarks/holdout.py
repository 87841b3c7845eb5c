"""The held-out simulator cases of ``mfsmc-jax estimate`` (``sweeps/holdout/``, issue 32 item 5):
their ground truth by crude Monte Carlo, and the judge of the default method by the rule fixed
in ``sweeps/holdout/README.md``.

    nice -n 19 python benchmarks/holdout.py truth-run --root /work/truth_runs   # flies (hours)
    python benchmarks/holdout.py truth --root /work/truth_runs                  # pools -> JSON
    python benchmarks/holdout.py judge --root /work/judge_runs                  # the final check

**truth-run** flies, round-robin over the cases (so that a run cut short leaves every case
some flights), crude runs of the CLI (``--method crude --target-cov 1e-9``: no sequential stop,
each run flies its whole budget) of :data:`RUN_FLIGHTS` flights in batches of :data:`BATCH`,
one folder per (case, seed): ``ROOT/<case>/seed_<s>``, seeds ``1000, 1001, ...`` (never 0-9,
the judge's). A finished folder (``estimate.json``) is skipped, a started one resumed
(``--resume``), so the same command continues where it stopped; ``--runs`` sets the number of
seeds per case (8 x 131,072 = 1,048,576 flights).

**truth** pools every batch flown so far (``ROOT/<case>/seed_*/chunks/batch_*.parquet``, finished
runs or not: every batch of a fixed-n crude run is an independent sample of the law, so k/n over
whole batches is unbiased) and writes per case ``k``, ``n``, ``k/n``, its Clopper-Pearson 95%
interval and ``+-``, each run's seed, flights and failures, and the build the flights were made
with (each manifest's :func:`mfsmc_jax.engine.sweep.build_record` without its long ``resolved``
table, which must agree across a case's runs) into ``benchmarks/holdout_truth.json``. A failure
is a flight whose status is ``unstable`` (the event of the cases), counted from the ``status``
column, so that it does not depend on the score behind the samplers.

**judge** runs the ten seeded repeats of the default method on each case and applies the pass
rule of ``sweeps/holdout/README.md`` against the stored truth (refusing a case whose truth is
wider than +-15%); writes ``benchmarks/holdout_judge.json`` and exits 1 when the rule fails.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mfsmc_jax import runtime  # noqa: E402
from mfsmc_jax.analysis import rare  # noqa: E402

CASES = ("p1e-2", "p1e-3", "p2e-4")
LAW = "mfsmc_state"
RUN_FLIGHTS = 2**17  # flights per truth run (16 batches)
BATCH = 8192
FIRST_SEED = 1000
JUDGE_SEEDS = tuple(range(10))
TRUTH_MAX_HALF_WIDTH = 0.15  # a case is judged only once its truth is at least this tight
MISSES_PER_CASE, MISSES_ALL = 2, 4  # rule 1
TRUSTED_HALF_WIDTH = 0.35  # rule 2
GOALS = {"p1e-2": 5000, "p1e-3": 8000, "p2e-4": 20000}  # rule 3: flights for +-30%
GOAL_HALF_WIDTH, GOAL_RUNS = 0.30, 8
# the sources behind a judge's numbers: the command's estimate chain and its cases (the record's
# build; tests/test_holdout.py fails when they change: a changed default is judged again)
# (the modules with their imports; the command's own files as files: the CLI package imports
# every command, which would tie a judge to them all)
JUDGE_MODULES = ("mfsmc_jax.engine.estimate", "mfsmc_jax.config.estimate", "mfsmc_jax.outputs.estimate")
JUDGE_FILES = (
    "mfsmc_jax/cli/estimate.py",
    "mfsmc_jax/cli/options.py",
    *(f"sweeps/holdout/estimate_{case}.toml" for case in CASES),
)


def config(case: str) -> Path:
    return ROOT / "sweeps" / "holdout" / f"estimate_{case}.toml"


def cli() -> list[str]:
    exe = Path(sys.executable).with_name("mfsmc-jax")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "mfsmc_jax.cli"]


def schedule(runs: int, cases: tuple[str, ...]) -> list[tuple[str, int]]:
    """The order of the truth runs, fixed in advance (never chosen from the failures seen, which
    would make k/n a sequential estimate): round-robin, the rarest case twice per round (it needs
    the most flights: its ``runs`` is doubled)."""
    order = []
    for k in range(runs):
        for case in sorted(cases, key=CASES.index, reverse=True):
            order.append((case, k))
            if case == "p2e-4":
                order.append((case, runs + k))
    return order


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return True


def truth_run(root: Path, runs: int, cases: tuple[str, ...]) -> None:
    for case, k in schedule(runs, cases):
        seed = FIRST_SEED + k
        folder = root / case / f"seed_{seed}"
        lock = folder.with_name(folder.name + ".running")  # the pid flying it
        if (folder / "estimate.json").exists():
            continue
        if lock.exists() and _alive(int(lock.read_text() or 0)):
            print(f"{folder}: flown by process {lock.read_text()} now; skipped", flush=True)
            continue
        cmd = [*cli(), "estimate", str(config(case)), "--controller", LAW, "--out", str(folder)]
        cmd += ["--method", "crude", "--budget", str(RUN_FLIGHTS), "--target-cov", "1e-9"]
        cmd += ["--seed", str(seed), "--set", f"estimate.batch={BATCH}"]
        if folder.exists() and any(folder.iterdir()):
            cmd.append("--resume")
        print(" ".join(cmd), flush=True)
        folder.parent.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        proc = subprocess.Popen(cmd)
        lock.write_text(str(proc.pid))
        rc = proc.wait()
        lock.unlink(missing_ok=True)
        print(f"{case} seed {seed}: exit {rc}, {time.perf_counter() - started:.0f} s", flush=True)
        if rc not in (0, 3):  # 3: a fixed-n run's c.o.v. is above its 1e-9 target, as meant
            raise SystemExit(rc)


def pool_case(folder: Path) -> dict | None:
    runs, builds = [], []
    for run in sorted(r for r in folder.glob("seed_*") if r.is_dir()):
        manifest = json.loads((run / "manifest.json").read_text())
        assert manifest["method"] == "crude" and manifest["target_cov"] <= 1e-6, (
            f"{run}: not a fixed-n crude run"
        )
        build = {k: v for k, v in manifest["build"].items() if k != "resolved"}
        builds.append(build)
        n = k = 0
        for chunk in sorted((run / "chunks").glob("batch_*.parquet")):
            status = pd.read_parquet(chunk, columns=["status"])["status"]
            n += len(status)
            k += int((status == "unstable").sum())
        runs.append(
            {
                "seed": int(manifest["seed"]),
                "flights": n,
                "failures": k,
                "finished": (run / "estimate.json").exists(),
                "config_hash": manifest["config_hash"],
            }
        )
    if not runs:
        return None
    assert len({r["config_hash"] for r in runs}) == 1, f"{folder}: runs of different configs"
    assert all(b == builds[0] for b in builds), f"{folder}: runs made by different builds"
    n = sum(r["flights"] for r in runs)
    k = sum(r["failures"] for r in runs)
    lo, hi = rare.clopper_pearson(k, n)
    p = k / n if n else math.nan
    return {
        "flights": n,
        "failures": k,
        "p": p,
        "ci_low": lo,
        "ci_high": hi,
        "half_width": max(p - lo, hi - p) / p if p > 0 else math.inf,
        "runs": runs,
        "build": builds[0],
        "config": config(case=folder.name).relative_to(ROOT).as_posix(),
    }


def truth(root: Path, out: Path) -> None:
    record = {
        "about": "crude ground truth of the held-out cases (benchmarks/holdout.py truth); "
        "each run: the CLI's crude method, fixed n (--target-cov 1e-9), batch 8192",
        "law": LAW,
        "event": "unstable",
        "cases": {},
    }
    for case in CASES:
        row = pool_case(root / case)
        if row is not None:
            record["cases"][case] = row
            print(
                f"{case}: {row['failures']} of {row['flights']} flights, p = {row['p']:.4g} "
                f"[{row['ci_low']:.4g}, {row['ci_high']:.4g}] (+-{100 * row['half_width']:.0f}%), "
                f"{len(row['runs'])} run(s)"
            )
    out.write_text(json.dumps(record, indent=1, default=float) + "\n")
    print(f"wrote {out}")


def judge(root: Path, truth_file: Path, out: Path) -> int:
    stored = json.loads(truth_file.read_text())["cases"]
    rows, verdict = [], {}
    for case in CASES:
        t = stored.get(case)
        if t is None or t["half_width"] > TRUTH_MAX_HALF_WIDTH:
            print(f"{case}: its truth is not yet within +-15%: fly more (truth-run), not judged")
            continue
        for seed in JUDGE_SEEDS:
            folder = root / case / f"seed_{seed}"
            cmd = [*cli(), "estimate", str(config(case)), "--controller", LAW, "--out", str(folder)]
            cmd += ["--seed", str(seed), "--quiet"]
            if folder.exists() and any(folder.iterdir()):
                cmd.append("--resume")
            rc = subprocess.call(cmd)
            est = json.loads((folder / "estimate.json").read_text())
            p, lo, hi = float(est["p_fail"]), float(est["ci_low"]), float(est["ci_high"])
            pm = max(p - lo, hi - p) / p if p > 0 else math.inf
            rows.append(
                {
                    "case": case,
                    "seed": seed,
                    "exit": rc,
                    "p": p,
                    "ci_low": lo,
                    "ci_high": hi,
                    "half_width": pm,
                    "flights": int(est["flights"]),
                    "trustworthy": est.get("trustworthy"),
                    "reasons": est.get("reasons"),
                    "covers": lo <= t["p"] <= hi,
                    "misses": hi < t["ci_low"] or lo > t["ci_high"],
                    "goal": rc == 0 and pm <= GOAL_HALF_WIDTH and int(est["flights"]) <= GOALS[case],
                }
            )
    ok = True
    for case in CASES:
        mine = [r for r in rows if r["case"] == case]
        if not mine:
            continue
        trusted = [r for r in mine if r["exit"] == 0]
        misses = sum(r["misses"] for r in trusted)
        rule2 = all(r["p"] > 0 and r["half_width"] <= TRUSTED_HALF_WIDTH for r in trusted)
        verdict[case] = {
            "misses_exit0": misses,
            "rule1": misses <= MISSES_PER_CASE,
            "rule2": rule2,
            "covers_exit0": sum(r["covers"] for r in trusted),
            "exit0": len(trusted),
            "covers_all": sum(r["covers"] for r in mine),
            "goal_runs": sum(r["goal"] for r in mine),
            "goal_met": sum(r["goal"] for r in mine) >= GOAL_RUNS,
        }
        ok &= verdict[case]["rule1"] and rule2
        print(case, verdict[case])
    all_misses = sum(r["misses"] for r in rows if r["exit"] == 0)
    ok &= all_misses <= MISSES_ALL and len(verdict) == len(CASES)
    record = {
        "pass": ok,
        "misses_exit0_all": all_misses,
        "cases": verdict,
        "runs": rows,
        "build": runtime.build_stamp(JUDGE_MODULES, JUDGE_FILES),
    }
    out.write_text(json.dumps(record, indent=1, default=float) + "\n")
    print(f"pass: {ok}; wrote {out}")
    return 0 if ok else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=("truth-run", "truth", "judge"))
    ap.add_argument("--root", type=Path, default=Path(os.environ.get("HOLDOUT_ROOT", "/work/truth_runs")))
    ap.add_argument("--runs", type=int, default=8, help="truth-run: seeds per case (8 x 131,072 flights)")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if args.what == "truth-run":
        truth_run(args.root, args.runs, tuple(args.cases))
        return 0
    if args.what == "truth":
        truth(args.root, args.out or ROOT / "benchmarks" / "holdout_truth.json")
        return 0
    return judge(
        args.root,
        ROOT / "benchmarks" / "holdout_truth.json",
        args.out or ROOT / "benchmarks" / "holdout_judge.json",
    )


if __name__ == "__main__":
    sys.exit(main())
