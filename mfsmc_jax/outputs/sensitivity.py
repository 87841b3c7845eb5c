"""The files of ``mfsmc-jax sensitivity``: a :class:`~mfsmc_jax.engine.sensitivity.SensitivityRun`
on disk.

``DIR/flights.parquet`` (the design's flights so far: ``flight, block, input, row, noise_id``, the
parameter values, every metric, ``status``, ``cause``), ``DIR/manifest.json`` (the run, its build
record, the counts by status, the notes on each metric) and, once the design is complete,
``DIR/sobol.parquet`` (``parameter, metric, S1, S1_lo, S1_hi, ST, ST_lo, ST_hi``) and
``DIR/sobol.png`` (:func:`mfsmc_jax.plotting.sensitivity.sobol_bars`), ``DIR/regional.parquet``
(which inputs drive failure, from the failures: :func:`mfsmc_jax.analysis.regional.failure_shift`,
column ``source``) and ``DIR/regional.png`` (:func:`~mfsmc_jax.plotting.sensitivity.failure_shift_bars`).
"""

from __future__ import annotations

from pathlib import Path

from mfsmc_jax.engine import results
from mfsmc_jax.engine import sensitivity as engine
from mfsmc_jax.engine.sensitivity import SensitivityRun
from mfsmc_jax.plotting.common import save
from mfsmc_jax.plotting.sensitivity import failure_shift_bars, sobol_bars


def write_outputs(run: SensitivityRun, out: str | Path, versions: dict[str, str]) -> list[Path]:
    """Write the run's files into ``out`` (module docstring); returns them."""
    folder = Path(out)
    s = run.sens
    results.write_table(folder / "flights.parquet", run.flights)
    written = [folder / "flights.parquet"]
    manifest = results.load_manifest(folder)
    manifest.update(
        finished=run.complete,
        flights_done=len(run.flights),
        flights_this_run=run.flown_now,
        seconds_this_run=round(run.seconds, 3),
        counts=engine.counts(run.flights),
        versions=versions,
    )
    if run.sobol is not None:
        results.write_table(folder / "sobol.parquet", run.sobol.table)
        title = f"{s.controller}: Sobol' indices, {s.n_flights} flights ({s.n} rows), 95% bootstrap intervals"
        written.append(folder / "sobol.parquet")
        written += save(sobol_bars(run.sobol.table, list(s.metrics), title), folder / "sobol")
        if run.regional is not None:
            results.write_table(folder / "regional.parquet", run.regional)
            written.append(folder / "regional.parquet")
            title = f"{s.controller}: which inputs drive failure (KS, 95% DKW intervals)"
            written += save(failure_shift_bars(run.regional, title), folder / "regional")
        manifest["notes"] = run.sobol.notes
        manifest["files"] = [p.name for p in written]
    results.write_json(folder / "manifest.json", results.json_safe(manifest))
    return [*written, folder / "manifest.json"]
