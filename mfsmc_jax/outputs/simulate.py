"""The files of ``mfsmc-jax simulate``: one or several flights with their traces and a figure."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from mfsmc_jax.engine.flights import Flight
from mfsmc_jax.engine.results import json_safe
from mfsmc_jax.plotting.flights import flight_figure


def write_flights(
    out: Path, flights: Mapping[str, Flight], record: Mapping[str, Any], title: str, *, compare: bool
) -> list[Path]:
    """Write ``out/metrics.json`` (``record``, non-finite numbers as null), ``out/trace.parquet``
    and ``out/flight.png`` (every flight's trace, labelled by its control law, under ``title``);
    returns their paths. Also ``out/manifest.json``, the folder's kind
    (:mod:`mfsmc_jax.engine.folders`), which other commands read.

    ``flights``: control law -> flight. ``compare``: the traces are stacked in one table with a
    ``controller`` column; otherwise there is one flight and its trace is written as it is.
    """
    files = [out / "metrics.json", out / "trace.parquet", out / "flight.png"]
    (out / "manifest.json").write_text(
        json.dumps({"kind": "simulate", "files": [f.name for f in files]}) + "\n"
    )
    files[0].write_text(json.dumps(json_safe(dict(record)), indent=2, allow_nan=False))
    if compare:
        traces = [f.trace.assign(controller=law) for law, f in flights.items()]
        pd.concat(traces, ignore_index=True).to_parquet(files[1], index=False)
    else:
        (flight,) = flights.values()
        flight.trace.to_parquet(files[1], index=False)
    fig = flight_figure({law: f.trace for law, f in flights.items()}, title=title)
    fig.figure.savefig(files[2], dpi=120)
    return files
