"""The files of ``mfsmc-jax tune``: a :class:`~mfsmc_jax.engine.tune.TuneRun` on disk."""

from __future__ import annotations

from pathlib import Path

from mfsmc_jax.controllers import plugins
from mfsmc_jax.engine import results
from mfsmc_jax.engine import tune as engine
from mfsmc_jax.engine.tune import TuneRun
from mfsmc_jax.plotting.tune import convergence_figure


def write_outputs(
    run: TuneRun,
    out: str | Path,
    versions: dict[str, str],
    source: str | Path | None = None,
    device: str | None = None,
) -> list[Path]:
    """``tuned.toml``, ``history.parquet``, ``manifest.json``, ``convergence.png`` in ``out``; with
    held-out flights ``holdout.parquet``; with ``source`` (the config file) its copy ``tune.toml``.
    ``device``: the engine's description (default: the local devices)."""
    t, r = run.tune, run.result
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    header = (
        f"Tuned by `mfsmc-jax tune` ({t.controller}, {len(t.gains)} gains): cost {r.start_cost:.6g} -> "
        f"{r.best_cost:.6g} over {t.flights_per_candidate} flights per candidate, "
        f"{run.flights_used} flights used{' (interrupted)' if r.interrupted else ''}.\n"
        f"A complete scenario: fly it with `mfsmc-jax simulate {folder / 'tuned.toml'}`."
    )
    text = engine.tuned_toml(t, r.best, header)
    toml_path = folder / "tuned.toml"
    results.write_atomic(toml_path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    results.write_table(folder / "history.parquet", r.history)
    written = [toml_path, folder / "history.parquet"]
    if source is not None:  # the config as given, comments included (a report reads its role)
        config_text = Path(source).read_text(encoding="utf-8")
        results.write_atomic(folder / "tune.toml", lambda tmp: tmp.write_text(config_text, encoding="utf-8"))
        written.append(folder / "tune.toml")
    if run.holdout is not None:
        results.write_table(folder / "holdout.parquet", run.holdout)
        written.append(folder / "holdout.parquet")
    manifest = {
        "kind": "tune",  # mfsmc_jax.engine.folders
        "config": t.raw,
        "controller": t.controller,
        "budget": t.budget,
        "seed": t.seed,
        "population": t.population,
        "sigma0": t.sigma0,
        "flights_per_candidate": t.flights_per_candidate,
        "flights_used": run.flights_used,
        "generations": r.generations,
        "stop": r.stop,
        "finished": not r.interrupted,
        "start_cost": r.start_cost,
        "best_cost": r.best_cost,
        "gains": {
            p: {"start": x0, "tuned": float(x1), "bounds": [lo, hi], "log_scale": lo > 0}
            for p, x0, x1, lo, hi in zip(t.gains, t.start, r.best, t.lo, t.hi)
        },
        "cost_weights": dict(t.cost),
        "effort": {"90": run.effort(0.9), "99": run.effort(0.99)},
        "holdout": (
            None
            if t.holdout is None
            else {
                "seeds": t.holdout.seeds,
                "seed": t.holdout.seed,
                **(engine.holdout_summary(run.holdout) if run.holdout is not None else {}),
            }
        ),
        "source": str(source) if source is not None else None,
        "config_hash": t.sweep.digest(),
        "seconds": round(run.seconds, 3),
        "seconds_this_run": round(run.seconds, 3),
        "n_devices": run.n_devices,
        "device": device or f"{run.n_devices} local device(s)",
        "package_version": versions.get("mfsmc_jax"),
        "jax_version": versions.get("jax"),
        "versions": versions,
        **plugins.manifest_entry(t.sweep.params),
    }
    results.write_json(folder / "manifest.json", results.json_safe(manifest))
    fig = convergence_figure(r.history, t.gains, t.lo, t.hi, title=f"{t.controller}: {folder.name}")
    fig.figure.savefig(folder / "convergence.png", dpi=110)
    return [*written, folder / "manifest.json", folder / "convergence.png"]
