"""The files of ``mfsmc-jax estimate``: an :class:`~mfsmc_jax.engine.estimate.EstimateRun` on disk.

* ``estimate.json``: ``p_fail`` (null where the method has no estimate: a subset run that never
  reached the failure level, ``upper_bound`` then), ``ci_low``, ``ci_high`` (95%), ``cov``,
  ``flights``, ``method``, ``trustworthy`` and ``reasons`` (why not, one sentence each; empty:
  trust it) with ``advice`` (what to do), ``event``, ``controller``, ``distribution`` (each
  random axis' law and truncation), the method's own numbers (effective sample size, levels,
  ...) and ``history`` (the estimate after each batch); not written for an interrupted run.
* ``flights.parquet``: every flight flown: ``flight`` (its noise id), ``z0..`` (its point in the
  standard normal space), the parameters, the metrics, ``status``, ``score``, ``failed`` and the
  sampler's labels (``stage``; ``weight`` and ``used`` for importance sampling, ``level``,
  ``chain`` and ``accepted`` for subset simulation).
* ``manifest.json``: the job, the streams, the build record, the versions, ``finished``.
* ``convergence.png`` and ``failures.png`` (:mod:`mfsmc_jax.plotting.estimate`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from mfsmc_jax.analysis import rare
from mfsmc_jax.engine import results
from mfsmc_jax.engine.estimate import EstimateRun
from mfsmc_jax.plotting.estimate import convergence_figure, failures_figure


def estimate_record(run: EstimateRun) -> dict[str, Any]:
    """What ``estimate.json`` holds (module docstring)."""
    assert run.estimate is not None
    e, job = run.estimate, run.job
    return {
        **e.as_dict(),
        "event": job.event.describe(),
        "controller": job.controller,
        "distribution": job.describe(),
        "budget": job.budget,
        "target_cov": job.target_cov,
        "seed": job.seed,
        "duration": job.sweep.config.duration,
        "half_width": e.half_width(),
        "advice": [] if e.trustworthy else advice(run),
        "history": e.history,
    }


def write_outputs(run: EstimateRun, out: str | Path, versions: dict[str, str]) -> list[Path]:
    """Write the folder's files (module docstring); returns the paths written."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    if run.estimate is not None:
        results.write_json(folder / "estimate.json", results.json_safe(estimate_record(run)))
        files.append(folder / "estimate.json")
    results.write_table(folder / "flights.parquet", run.flights)
    manifest = {**run.manifest, "versions": versions}
    results.write_json(folder / "manifest.json", results.json_safe(manifest))
    files += [folder / "flights.parquet", folder / "manifest.json"]
    title = f"{run.job.controller}: P({run.job.event.describe()}), {run.job.method}"
    if run.estimate is not None:
        e = run.estimate
        fig = convergence_figure(e.history, title, method=e.method, info=e.info, reasons=e.reasons)
        fig.figure.savefig(folder / "convergence.png", dpi=110)
        files.append(folder / "convergence.png")
    if len(run.flights):
        fig = failures_figure(run.flights, run.job.sweep.random, title)
        fig.figure.savefig(folder / "failures.png", dpi=110)
        files.append(folder / "failures.png")
    return files


def summary(run: EstimateRun) -> str:
    """The estimate in a few lines."""
    job = run.job
    lines = [
        f"controller {job.controller}: P({job.event.describe()}) over "
        + ", ".join(f"{a.path} ~ {a.dist}{list(a.args)}" for a in job.sweep.random)
        + f" and the sensor noise; {job.sweep.config.duration:g} s flights"
    ]
    e = run.estimate
    if e is None:
        lines.append(f"interrupted after {len(run.flights)} flights: no estimate yet (--resume continues)")
        return "\n".join(lines)
    extra = ""
    if "ess" in e.info:
        extra = f", effective sample size {e.info['ess']:.0f} (of {e.info.get('estimate_flights', 0)} draws)"
    if "runs" in e.info:
        extra = f", {e.info['runs']} run(s) of {e.info['levels']} level(s)"
        if math.isfinite(e.info.get("cov_independent", math.nan)):
            extra += (
                f"; c.o.v. {e.info['cov_independent']:.3g} if the levels were independent, "
                f"{e.info['cov_correlated']:.3g} if fully correlated"
            )
            if math.isfinite(e.info.get("cov_between_runs", math.nan)):
                extra += f", {e.info['cov_between_runs']:.3g} from the spread between the runs"
    if "failures" in e.info:
        extra += f"; {e.info['failures']} failing flight(s) behind it"
    if e.p == e.p:
        lines.append(
            f"{e.method}: p = {e.p:.4g}, 95% interval [{e.ci_low:.4g}, {e.ci_high:.4g}] "
            f"({e.sides_text()}), c.o.v. {e.cov:.3g}, {e.flights} flights{extra}"
        )
    else:
        lines.append(
            f"{e.method}: NO ESTIMATE: the failure level was not reached; P(failure) <= "
            f"{e.info.get('upper_bound', math.nan):.4g} (what the levels reached), 95% interval "
            f"[0, {e.ci_high:.4g}], {e.flights} flights{extra}"
        )
    lines.append(
        "trustworthy: yes" if e.trustworthy else f"trustworthy: NO ({len(e.reasons)} reason(s), on stderr)"
    )
    lines.append(f"{run.flown_this_run} flights flown in this run, {run.seconds:.1f} s on {run.device}")
    return "\n".join(lines)


def advice(run: EstimateRun) -> list[str]:
    """What to do about an untrustworthy estimate (:func:`mfsmc_jax.analysis.rare.advice`), and
    after a poor score (:mod:`mfsmc_jax.analysis.score_check`) what does not follow the score."""
    e = run.estimate
    assert e is not None
    out = rare.advice(e, target_cov=run.job.target_cov)
    if any(r.startswith("a poor score") for r in e.reasons):
        out.insert(
            0,
            "a method that does not follow the score: the crude run below, or `[estimate] score_dofs` "
            "naming only the DOFs whose errors lead to the failures",
        )
    return out


def warning(run: EstimateRun) -> str:
    """The stderr warning of an untrustworthy estimate: each reason, then what to do
    (:func:`mfsmc_jax.analysis.rare.advice`)."""
    e = run.estimate
    assert e is not None
    lines = [f"warning: this estimate is not to be trusted ({e.method}, {e.flights} flights):"]
    lines += [f"  - {r}" for r in e.reasons]
    lines.append("what to do:")
    lines += [f"  - {a}" for a in advice(run)]
    lines.append("(exit status 3: a result was written, but not one to act on)")
    return "\n".join(lines)
