"""The files of ``mfsmc-jax margin``: a :class:`~mfsmc_jax.engine.margin.MarginResult` on disk."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from mfsmc_jax.engine import results
from mfsmc_jax.engine.margin import MarginResult, manifest
from mfsmc_jax.plotting.margin import margin_figure


def write_outputs(
    result: MarginResult, out: str | Path, versions: Mapping[str, str] | None = None
) -> list[Path]:
    """Write ``margins.parquet`` (:attr:`MarginResult.table`), ``flights.parquet`` (every flight
    flown), ``manifest.json`` (:func:`~mfsmc_jax.engine.margin.manifest` with ``versions``) and
    ``margins.png`` (:func:`~mfsmc_jax.plotting.margin.margin_figure`) into ``out``; returns
    their paths in that order."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "margins.parquet", out / "flights.parquet", out / "manifest.json", out / "margins.png"]
    results.write_table(files[0], result.table)
    results.write_table(files[1], result.flights)
    results.write_json(files[2], results.json_safe(manifest(result, versions)))
    s = result.search
    name = Path(s.source).stem if s.source else "margin"
    fig = margin_figure(
        result.table, s.axis, lo=s.lo, hi=s.hi, title=f"{name}: where {s.seeds} seeds stop flying stable"
    )
    results.write_atomic(files[3], lambda tmp: fig.figure.savefig(tmp, dpi=130, format="png"))
    return files
