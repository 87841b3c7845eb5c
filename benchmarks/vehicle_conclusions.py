"""Do the paper's conclusions travel to other vehicles? (issue 35, item 4)

    nice -n 10 python benchmarks/vehicle_conclusions.py                 # every vehicle and part
    python benchmarks/vehicle_conclusions.py --vehicles crazyflie2 --parts claim margins
    python benchmarks/vehicle_conclusions.py --table [--write-docs]      # the tables from the JSON

For each vehicle (``--set vehicle=NAME`` on the shipped configs; ``ardrone2``, the paper's, is the
baseline) and the laws ``pid``, ``mfsmc_input``, ``mfsmc_state`` and the example plugin ``lqr``
(``examples/plugins/lqr.py``), through the CLI as a user runs it:

* **claim (f)** (MFSMC vs the fair PID): ``mfsmc-jax sweep sweeps/paper/pid_vs_mfsmc.toml``
  (256 seeds, 10 s, the vehicle's default trajectory, every law on the same noise) with ``lqr``
  added to its controllers; the report's own claim module
  (:func:`mfsmc_jax.report.claims.pid_vs_mfsmc.evaluate`) judges the three laws of the claim
  (its checks, verdict and MFSMC/PID ratios of mean RMS per DOF with 95% paired bootstrap
  intervals); LQR/PID by the same ratios, shown, not in the verdict. The verdict rests on the
  claim's main sweep only: the hover-thrust PID (``pid_design.HOVER_THRUST_Z``) is the AR.Drone's
  and is not flown, so ardrone2's verdict has 10 checks, not the report's 18.
* **delay margins against lambda**: ``mfsmc-jax margin sweeps/vehicles/margins.toml --axis
  delay.input --lo 0 --hi 0.4`` (30 s hover, 8 seeds, lambda in {0.5, 1, 1.5, 2, 3}; resolution
  6.25 ms; no ``--linear``: its compile costs more than the flights on the shared machine), and
  ``margins_fine``, the same over ``[0, 0.05]`` (0.78 ms) for the vehicles' small margins.
* **P(unstable)**: ``mfsmc-jax estimate sweeps/vehicles/estimate.toml --controller LAW`` with the
  command's default method, budget and target c.o.v., seed 0, and the rotor lag's axis
  ``normal(tau0, 0.12 tau0)`` in ``[0.6, 1.4] tau0`` (:func:`tau_axis`) added by ``--set``; the
  distributions were fixed (committed) before any vehicle's result.

Each run has its own folder under ``--work`` and is resumed or skipped when it is there (a sweep
and an estimate resume; a finished margin search is read again; an unfinished one is flown
again; so after a change of the package delete ``--work`` first, or its old flights are read with
the new build's stamp). Writes ``--json`` (``benchmarks/vehicle_conclusions.json``): per vehicle
and part the numbers, the commands, the CPU seconds and the build stamp
(:func:`mfsmc_jax.runtime.build_stamp` of the part's :data:`DIGEST_MODULES` and
:data:`DIGEST_FILES`); parts and vehicles already stored and not re-run are kept. ``--table``
prints the markdown tables (:func:`tables`), ``--write-docs`` puts them into ``docs/results.md``
between its markers; ``tests/test_vehicle_conclusions.py`` checks the stamps and that the docs hold
the tables of the stored JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, cast

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

VEHICLES = ("ardrone2", "crazyflie2", "hummingbird")
LAWS = ("pid", "mfsmc_input", "mfsmc_state", "lqr")
CLAIM_LAWS = ("pid", "mfsmc_input", "mfsmc_state")  # the laws claim (f) is about
PARTS = ("claim", "margins", "margins_fine", "estimate")
PLUGIN = "examples/plugins/lqr.py"
CLAIM_CONFIG = "sweeps/paper/pid_vs_mfsmc.toml"
MARGIN_CONFIG = "sweeps/vehicles/margins.toml"
ESTIMATE_CONFIG = "sweeps/vehicles/estimate.toml"
MARGIN_AXIS, MARGIN_LO = "delay.input", 0.0
MARGIN_HI = {
    "margins": 0.4,
    "margins_fine": 0.05,
}  # s: the whole range, and the small margins'  (resolution hi / 64)
TAU_REL_SD, TAU_LO, TAU_HI = 0.12, 0.6, 1.4  # the rotor lag's relative spread and truncation
ESTIMATE_SEED = 0
# The sources behind each part's numbers (the engine and config modules it runs, the CLI command's
# file, the report's claim module; not the whole CLI package, which would tie every part to every
# command), and the files every part reads.
_COMMON_MODULES = ("mfsmc_jax.config.scenario", "mfsmc_jax.vehicles")
DIGEST_MODULES = {
    "claim": (
        "mfsmc_jax.engine.sweep",
        "mfsmc_jax.report.runs",
        "mfsmc_jax.report.claims.pid_vs_mfsmc",
        *_COMMON_MODULES,
    ),
    "margins": (
        "mfsmc_jax.engine.margin",
        "mfsmc_jax.config.margin",
        "mfsmc_jax.outputs.margin",
        *_COMMON_MODULES,
    ),
    "estimate": (
        "mfsmc_jax.engine.estimate",
        "mfsmc_jax.config.estimate",
        "mfsmc_jax.outputs.estimate",
        *_COMMON_MODULES,
    ),
}
_COMMON_FILES = (
    "benchmarks/vehicle_conclusions.py",
    PLUGIN,
    "mfsmc_jax/cli/__init__.py",
    "mfsmc_jax/cli/options.py",
    "mfsmc_jax/vehicles/ardrone2.toml",
    "mfsmc_jax/vehicles/crazyflie2.toml",
    "mfsmc_jax/vehicles/hummingbird.toml",
)
DIGEST_FILES = {
    "claim": ("mfsmc_jax/cli/sweep.py", CLAIM_CONFIG, *_COMMON_FILES),
    "margins": ("mfsmc_jax/cli/margin.py", MARGIN_CONFIG, *_COMMON_FILES),
    "estimate": ("mfsmc_jax/cli/estimate.py", ESTIMATE_CONFIG, *_COMMON_FILES),
}
DIGEST_MODULES["margins_fine"], DIGEST_FILES["margins_fine"] = (
    DIGEST_MODULES["margins"],
    DIGEST_FILES["margins"],
)
DOCS = ROOT / "docs" / "results.md"
BEGIN, END = "<!-- vehicle_conclusions: begin (generated) -->", "<!-- vehicle_conclusions: end -->"


def tau_axis(tau0: float) -> dict[str, Any]:
    """The rotor lag's law for a vehicle whose lag is ``tau0`` [s]: ``normal(tau0, 0.12 tau0)``
    truncated to ``[0.6 tau0, 1.4 tau0]`` (ardrone2, 0.25 s: estimate_mass.toml's)."""
    r = lambda x: float(f"{x:.6g}")  # noqa: E731
    return {"normal": [r(tau0), r(TAU_REL_SD * tau0)], "min": r(TAU_LO * tau0), "max": r(TAU_HI * tau0)}


def toml_inline(spec: dict[str, Any]) -> str:
    parts = [f"{k} = {json.dumps(v)}" for k, v in spec.items()]
    return "{ " + ", ".join(parts) + " }"


def vehicle_tau(vehicle: str) -> float:
    from mfsmc_jax.config.scenario import load_scenario

    params, _ = load_scenario(None, [f"vehicle={vehicle}"])
    return float(params.actuator.tau)


def cli(args: list[str], ok=(0,)) -> tuple[int, float]:
    """Run ``mfsmc-jax ARGS`` in a child process; returns (exit status, CPU seconds of the child)."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    command = [sys.executable, "-m", "mfsmc_jax.cli", *args]
    print("$ mfsmc-jax " + " ".join(args), flush=True)
    rc = subprocess.run(command, cwd=ROOT).returncode
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if rc not in ok:
        raise SystemExit(f"mfsmc-jax {' '.join(args)}: exit status {rc}")
    return rc, cpu


def shown(args: list[str]) -> str:
    return "mfsmc-jax " + " ".join(f"'{a}'" if any(c in a for c in ' []{}"') else a for a in args)


# --------------------------------------------------------------------------------------------
# claim (f)


def run_claim(vehicle: str, work: Path) -> dict[str, Any]:
    folder = work / f"claim_{vehicle}"
    laws = json.dumps(list(LAWS)).replace(" ", "")
    args = [
        "sweep",
        CLAIM_CONFIG,
        "--plugin",
        PLUGIN,
        "--set",
        f"vehicle={vehicle}",
        f"sweep.controllers={laws}",
        "--out",
        str(folder),
        "--quiet",
    ]
    cpu = 0.0
    if not (folder / "results.parquet").is_file():
        resume = ["--resume"] if folder.exists() else []
        _, cpu = cli(args + resume)
    return {
        "command": shown([a if a != str(folder) else "DIR" for a in args]),
        "cpu_s": cpu,
        **judge_claim(folder),
    }


def judge_claim(folder: Path) -> dict[str, Any]:
    """Claim (f) on a sweep folder of the four laws: the report's checks and verdict on the three
    laws of the claim, the ratios (MFSMC and LQR over PID), the mean RMS per law and DOF."""
    import numpy as np

    from mfsmc_jax.config.scenario import load_plugins
    from mfsmc_jax.names import DOFS
    from mfsmc_jax.report.claims import pid_vs_mfsmc
    from mfsmc_jax.report.runs import load_run, not_diverged

    load_plugins([PLUGIN])
    run = load_run(folder)
    table = run.table
    claim_run = dataclasses.replace(run, table=table[table["controller"].isin(CLAIM_LAWS)])
    result = pid_vs_mfsmc.evaluate({"pid_vs_mfsmc": claim_run})
    others = {law: run.law(law) for law in LAWS if law != "pid"}
    found = pid_vs_mfsmc._ratios(run.law("pid"), others)  # the claim's own pairing and bootstrap
    ratios = {
        law: {
            d: dict(zip(("pairs", "ratio", "ci_low", "ci_high", "approaches", "ids"), found[(law, d)]))
            for d in DOFS
        }
        for law in others
    }
    rms, diverged = {}, {}
    for law in LAWS:
        t = run.law(law)
        ok = not_diverged(t)
        rms[law] = {d: float(np.mean(ok[f"rms_{d}"].to_numpy())) if len(ok) else math.nan for d in DOFS}
        diverged[law] = [int(np.sum(t["diverged"].to_numpy(dtype=bool))), len(t)]
    return {
        "verdict": result.verdict,
        "checks": [{"text": c.text, "passed": c.passed} for c in result.checks],
        "ratios": ratios,
        "rms": rms,
        "diverged": diverged,
        "seeds": run.sweep.seeds,
        "duration": run.sweep.config.duration,
    }


# --------------------------------------------------------------------------------------------
# delay margins against lambda


def run_margins(vehicle: str, work: Path, part: str = "margins") -> dict[str, Any]:
    import pandas as pd

    folder = work / f"{part}_{vehicle}"
    args = [
        "margin",
        MARGIN_CONFIG,
        "--plugin",
        PLUGIN,
        "--set",
        f"vehicle={vehicle}",
        "--axis",
        MARGIN_AXIS,
        "--lo",
        f"{MARGIN_LO:g}",
        "--hi",
        f"{MARGIN_HI[part]:g}",
        "--out",
        str(folder),
        "--quiet",
    ]
    cpu = 0.0
    if not (folder / "margins.parquet").is_file():
        if folder.exists():  # a margin search keeps no partial results
            shutil.rmtree(folder)
        _, cpu = cli(args)
    t = pd.read_parquet(folder / "margins.parquet")
    manifest = json.loads((folder / "manifest.json").read_text())
    rows = []
    for r in t.to_dict("records"):
        lam = r.get("mfsmc.lam")
        rows.append(
            {
                "law": r["controller"],
                "lam": None if lam is None or not math.isfinite(lam) else float(lam),
                **{k: _num(r[k]) for k in ("critical", "critical_lo", "critical_hi")},
                **{k: _num(r[k]) for k in ("critical_ci_low", "critical_ci_high")},
                "crossing": str(r["crossing"]),
                "flights": int(r["flights"]),
            }
        )
    return {
        "command": shown([a if a != str(folder) else "DIR" for a in args]),
        "cpu_s": cpu,
        "tol": manifest["tol"],
        "seeds": manifest["seeds"],
        "flights": manifest["flights_used"],
        "rows": rows,
    }


def _num(x: Any) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


# --------------------------------------------------------------------------------------------
# P(unstable)


def run_estimates(vehicle: str, work: Path) -> dict[str, Any]:
    tau0 = vehicle_tau(vehicle)
    axis = tau_axis(tau0)
    out: dict[str, Any] = {"tau0": tau0, "tau_axis": axis, "seed": ESTIMATE_SEED, "laws": {}}
    for law in LAWS:
        folder = work / f"estimate_{vehicle}_{law}"
        args = [
            "estimate",
            ESTIMATE_CONFIG,
            "--controller",
            law,
            "--plugin",
            PLUGIN,
            "--seed",
            str(ESTIMATE_SEED),
            "--set",
            f"vehicle={vehicle}",
            f"sweep.random.actuator.tau={toml_inline(axis)}",
            "--out",
            str(folder),
            "--quiet",
        ]
        cpu, rc = 0.0, None
        if not (folder / "estimate.json").is_file():
            resume = ["--resume"] if folder.exists() else []
            rc, cpu = cli(args + resume, ok=(0, 3))  # 3: written, not trustworthy (data)
        e = json.loads((folder / "estimate.json").read_text())
        keep = ("p_fail", "ci_low", "ci_high", "cov", "flights", "method", "trustworthy", "reasons")
        keep += ("ess", "failures", "budget", "target_cov", "distribution", "event", "upper_bound", "stage")
        out["laws"][law] = {
            "command": shown([a if a != str(folder) else "DIR" for a in args]),
            "cpu_s": cpu,
            "exit": rc,
            **{k: e[k] for k in keep if k in e},
        }
        if e.get("stage") == "crude after the pilot":  # prior draws, unweighted: rates by bin
            out["laws"][law]["crude_details"] = crude_details(folder)
    return out


MASS_BINS = (0.75, 0.9, 0.95, 1.05, 1.1, 1.25)


def crude_details(folder: Path) -> dict[str, Any]:
    """Of an estimate whose flights are all prior draws: the failures' causes and the failure
    fraction per bin ``[a, b)`` of the true mass scale (the last bin closed)."""
    import numpy as np
    import pandas as pd

    f = pd.read_parquet(folder / "flights.parquet")
    if "used" in f:
        f = cast(pd.DataFrame, f[f["used"].to_numpy(dtype=bool)])
    failed = f["failed"].to_numpy(dtype=bool)
    m = f["plant.mass_scale"].to_numpy(dtype=np.float64)
    by_mass = []
    for a, b in zip(MASS_BINS[:-1], MASS_BINS[1:]):
        inside = (m >= a) & ((m < b) if b < MASS_BINS[-1] else (m <= b))
        by_mass.append(
            {"lo": a, "hi": b, "flights": int(np.sum(inside)), "failed": int(np.sum(failed & inside))}
        )
    causes = f.loc[failed, "cause"].astype(str).value_counts()
    return {"causes": {str(k): int(v) for k, v in causes.items()}, "by_mass": by_mass}


# --------------------------------------------------------------------------------------------
# the tables


DOF_NAMES = {"z": "z", "phi": "φ", "theta": "θ", "psi": "ψ"}


def _g(x: float | None, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.{digits}g}"


def _ms(x: float | None, digits: int = 0) -> str:
    return "-" if x is None else f"{1000 * x:.{digits}f}"


def claim_table(record: dict[str, Any]) -> list[str]:
    lines = [
        "| vehicle | law | z | φ | θ | ψ | diverged | claim (f) verdict |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for vehicle, v in record["vehicles"].items():
        c = v.get("claim")
        if c is None:
            continue
        passed = [k["passed"] for k in c["checks"] if k["passed"] is not None]
        verdict = f"{c['verdict']} ({sum(passed)}/{len(passed)} checks)"
        lines.append(
            f"| {vehicle} | pid (RMS) | "
            + " | ".join(_g(c["rms"]["pid"][d]) for d in DOF_NAMES)
            + f" | {c['diverged']['pid'][0]}/{c['diverged']['pid'][1]} | |"
        )
        for law, per in c["ratios"].items():
            cells = []
            for d in DOF_NAMES:
                r = per[d]
                mark = "" if r["approaches"] is None else ("" if r["approaches"] else " ✗")
                cells.append(f"{_g(r['ratio'])} [{_g(r['ci_low'])}, {_g(r['ci_high'])}]{mark}")
            shown_verdict = verdict if law in CLAIM_LAWS else "(not in the claim)"
            dv = c["diverged"][law]
            lines.append(
                f"| {vehicle} | {law} / pid | "
                + " | ".join(cells)
                + f" | {dv[0]}/{dv[1]} | {shown_verdict} |"
            )
    return lines


def margin_table(record: dict[str, Any], part: str = "margins") -> list[str]:
    digits = 0 if part == "margins" else 1  # ms shown
    lams: list[float] = sorted(
        {
            r["lam"]
            for v in record["vehicles"].values()
            if part in v
            for r in v[part]["rows"]
            if r["lam"] is not None
        }
    )
    lines = [
        "| vehicle | law | no λ (pid, lqr) | " + " | ".join(f"λ = {lam:g}" for lam in lams) + " |",
        "| --- | --- | ---: | " + " | ".join("---:" for _ in lams) + " |",
    ]

    def cell(r: dict[str, Any]) -> str:
        if r["critical"] is None:
            words = {
                "stable throughout": f"> {1000 * MARGIN_HI[part]:.0f}",
                "unstable throughout": "none (unstable at 0)",
            }
            return words.get(str(r["crossing"]), str(r["crossing"]))
        ci = ""
        if r["critical_ci_low"] is not None and r["critical_ci_high"] is not None:
            ci = f" [{_ms(r['critical_ci_low'], digits)}, {_ms(r['critical_ci_high'], digits)}]"
        return f"{_ms(r['critical'], digits)}{ci}"

    for vehicle, v in record["vehicles"].items():
        m = v.get(part)
        if m is None:
            continue
        for law in LAWS:
            rows = [r for r in m["rows"] if r["law"] == law]
            if not rows:
                continue
            if rows[0]["lam"] is None:  # a law that does not read lambda: one search
                lines.append(f"| {vehicle} | {law} | {cell(rows[0])} |" + " |" * len(lams))
                continue
            by = {r["lam"]: r for r in rows}
            lines.append(
                f"| {vehicle} | {law} | | "
                + " | ".join(cell(by[lam]) if lam in by else "-" for lam in lams)
                + " |"
            )
    return lines


def estimate_table(record: dict[str, Any]) -> list[str]:
    lines = [
        "| vehicle | law | P(unstable) [95%] | trustworthy | flights | method | rotor lag tau0 [s] |",
        "| --- | --- | --- | --- | ---: | --- | ---: |",
    ]
    for vehicle, v in record["vehicles"].items():
        est = v.get("estimate")
        if est is None:
            continue
        for law in LAWS:
            e = est["laws"].get(law)
            if e is None:
                continue
            p = e["p_fail"]
            if p is None:
                value = f"none; upper bound {_g(e.get('upper_bound'))}"
            else:
                value = f"{_g(p)} [{_g(e['ci_low'])}, {_g(e['ci_high'])}]"
            trust = "yes" if e["trustworthy"] else "no: " + ", ".join(_short(r) for r in e["reasons"])
            lines.append(
                f"| {vehicle} | {law} | {value} | {trust} | {e['flights']:,} | {e['method']} | {_g(est['tau0'])} |"
            )
    return lines


_SHORT = (  # a reason's head (before its colon) -> a table cell
    (r"the failure level was never reached.*", "failure level not reached"),
    (r"(\d+) failing flight\(s\) seen, fewer than (\d+)", r"\1 failures < \2"),
    (r"effective sample size ([\d.]+) below its floor (\d+)", r"ESS \1 < \2"),
    (r"c\.o\.v\. ([\d.]+) above the target ([\d.]+)", r"c.o.v. \1 > \2"),
    (r"no c\.o\.v\..*", "no c.o.v."),
)


def _short(reason: str) -> str:
    import re

    head = reason.split(":")[0]
    for pattern, repl in _SHORT:
        if re.fullmatch(pattern, head):
            return re.sub(pattern, repl, head)
    return head


def tables(record: dict[str, Any]) -> str:
    """The generated markdown (four tables), as docs/results.md holds it between its markers."""
    out = [
        "Claim (f): the ratio of mean RMS true tracking error law / PID per DOF over the paired flights "
        "[95% bootstrap interval] (✗: upper bound above 1.25, the claim's 'approaches or exceeds' "
        "fails); the pid row gives its mean RMS [m, rad].",
        "",
        *claim_table(record),
        "",
        "Delay margins [ms] (the input delay where more than half of the 8 seeds stop flying stable; "
        "[95% interval of the seeds' median]; resolution 6.25 ms; '> 400': stable over the whole range):",
        "",
        *margin_table(record),
        "",
        "The same search over [0, 50 ms], resolution 0.78 ms, where the margins are small:",
        "",
        *margin_table(record, "margins_fine"),
        "",
        "P(unstable) under the same relative uncertainty (the command's default method, seed 0):",
        "",
        *estimate_table(record),
    ]
    return "\n".join(out) + "\n"


def docs_block(text: str) -> str | None:
    """The generated part of docs/results.md (between the markers), None when it has none."""
    if BEGIN not in text or END not in text:
        return None
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n") + "\n"


def write_docs(record: dict[str, Any]) -> None:
    text = DOCS.read_text(encoding="utf-8")
    if docs_block(text) is None:
        raise SystemExit(f"{DOCS}: no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    DOCS.write_text(head + BEGIN + "\n" + tables(record) + END + tail, encoding="utf-8")


# --------------------------------------------------------------------------------------------


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--vehicles", nargs="+", default=list(VEHICLES))
    ap.add_argument("--parts", nargs="+", default=list(PARTS), choices=PARTS)
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "vehicle_conclusions")
    ap.add_argument("--json", type=Path, default=Path(__file__).with_suffix(".json"))
    ap.add_argument("--table", action="store_true", help="print the tables of the stored JSON, fly nothing")
    ap.add_argument("--write-docs", action="store_true", help="with --table: write them into docs/results.md")
    args = ap.parse_args()

    record: dict[str, Any] = {"vehicles": {}}
    if args.json.is_file():
        record = json.loads(args.json.read_text())
    if args.table:
        print(tables(record), end="")
        if args.write_docs:
            write_docs(record)
        return

    from mfsmc_jax.runtime import build_stamp

    runners = {
        "claim": run_claim,
        "margins": run_margins,
        "margins_fine": lambda v, w: run_margins(v, w, "margins_fine"),
        "estimate": run_estimates,
    }
    args.work.mkdir(parents=True, exist_ok=True)
    for vehicle in args.vehicles:
        entry = record["vehicles"].setdefault(vehicle, {})
        for part in args.parts:
            started = time.perf_counter()
            old = entry.get(part, {})
            entry[part] = runners[part](vehicle, args.work)
            entry[part]["wall_s"] = round(time.perf_counter() - started, 1)
            _keep_costs(old, entry[part])
            entry[part]["build"] = build_stamp(DIGEST_MODULES[part], DIGEST_FILES[part])
            record["vehicles"] = {v: record["vehicles"][v] for v in VEHICLES if v in record["vehicles"]} | {
                v: e for v, e in record["vehicles"].items() if v not in VEHICLES
            }
            args.json.write_text(json.dumps(record, indent=1, default=_plain, ensure_ascii=False) + "\n")
            print(f"{vehicle} {part}: {entry[part]['wall_s']:.0f} s; wrote {args.json}", flush=True)
    print(tables(record), end="")


def _keep_costs(old: dict[str, Any], new: dict[str, Any]) -> None:
    """A part read again from its folders (nothing flown: CPU 0) keeps the stored run's CPU and
    wall seconds, those of the flights."""
    if new.get("cpu_s") == 0.0 and "cpu_s" in old:
        new["cpu_s"], new["wall_s"] = old["cpu_s"], old.get("wall_s", new["wall_s"])
    for law, e in new.get("laws", {}).items():
        was = old.get("laws", {}).get(law, {})
        if e.get("cpu_s") == 0.0 and "cpu_s" in was:
            e["cpu_s"], e["exit"] = was["cpu_s"], was.get("exit")
    if "laws" in new and "wall_s" in old and all(e.get("cpu_s") for e in new["laws"].values()):
        new["wall_s"] = max(new["wall_s"], old["wall_s"])


def _plain(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x))


if __name__ == "__main__":
    main()
