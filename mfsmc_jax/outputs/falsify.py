"""The files of ``mfsmc-jax falsify``: a :class:`~mfsmc_jax.engine.falsify.FalsifyRun` on disk."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mfsmc_jax.controllers import plugins
from mfsmc_jax.engine import falsify as engine
from mfsmc_jax.engine import results
from mfsmc_jax.engine.falsify import FalsifyRun
from mfsmc_jax.engine.flights import DEFAULT_TRACE_EVERY
from mfsmc_jax.plotting.flights import flight_figure


def write_outputs(run: FalsifyRun, out: str | Path, versions: dict[str, str]) -> list[Path]:
    """``worst.toml``, ``history.parquet``, ``flights.parquet``, ``manifest.json`` and
    ``worst_flight.png`` in ``out``; re-flies ``worst.toml`` and records the cost it gives."""
    f, r, w = run.falsify, run.result, run.worst
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    toml_path = folder / "worst.toml"
    header = (
        f"Worst flight found by `mfsmc-jax falsify` ({f.controller}, objective {f.objective}): cost "
        f"{w['cost']:.9g}, {w['status']}{' (' + w['cause'] + ')' if w['cause'] else ''}, "
        f"{run.flights_used} flights used{' (interrupted)' if r.interrupted else ''}.\n"
        f"Its noise key is that of sweep flight {w['flight_id']} of master seed {f.sweep.seed}: "
        f"fold_in(fold_in(key({f.sweep.seed}), NOISE), {w['flight_id']}) (mfsmc_jax.streams),\n"
        f"its [noise] table below. Re-fly it: mfsmc-jax simulate {toml_path}"
    )
    text = engine.worst_toml(f, w, header)
    results.write_atomic(toml_path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    results.write_table(folder / "history.parquet", run.history)
    table = run.evaluator.table()
    results.write_table(folder / "flights.parquet", table)
    manifest: dict[str, Any] = {
        "kind": "falsify",  # mfsmc_jax.engine.folders
        "config": f.raw,
        "controller": f.controller,
        "method": run.method,
        "objective": f.objective,
        "cost_weights": dict(f.cost),
        "classify": f.sweep.classify.as_dict(),
        "box": {p: [lo, hi] for p, lo, hi in zip(f.paths, f.lo, f.hi)},
        "stop_at_unstable": f.stop_at_unstable,
        "budget": f.budget,
        "seed": f.seed,
        "population": f.population,
        "sigma0": f.sigma0,
        "flights_per_candidate": f.flights_per_candidate,
        "flights_used": run.flights_used,
        "generations": r.generations,
        "stop": r.stop,
        "finished": not r.interrupted,
        "worst": {
            **w,
            "noise": {
                "sweep_seed": f.sweep.seed,
                "flight_id": w["flight_id"],
                "key": f"fold_in(fold_in(key({f.sweep.seed}), NOISE), {w['flight_id']})",
            },
        },
        "first_unstable": run.first_unstable,
        "seconds": round(run.seconds, 3),
        "n_devices": run.n_devices,
        "versions": versions,
        **plugins.manifest_entry(f.sweep.params),
    }
    results.write_json(folder / "manifest.json", results.json_safe(manifest))
    again = engine.refly(folder, trace_every=DEFAULT_TRACE_EVERY)
    manifest["worst"]["refly"] = {
        "cost": again["cost"],
        "status": again["status"],
        "abs_diff": abs(again["cost"] - w["cost"]),
    }
    results.write_json(folder / "manifest.json", results.json_safe(manifest))
    found = ", ".join(f"{path} = {value:.4g}" for path, value in w["params"].items())
    title = f"{f.controller}: worst flight, cost {w['cost']:.4g} ({w['status']})\nat {found}"
    fig = flight_figure({f.controller: again["trace"]}, title=title)
    fig.figure.savefig(folder / "worst_flight.png", dpi=110)
    return [
        toml_path,
        folder / "history.parquet",
        folder / "flights.parquet",
        folder / "manifest.json",
        folder / "worst_flight.png",
    ]
