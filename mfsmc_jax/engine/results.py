"""Sweep results on disk: Parquet chunks written atomically, the merged table, the manifest.

Layout of a results directory::

    DIR/sweep.toml                 copy of the sweep config
    DIR/manifest.json              config, its hash, versions, device, timings, counts by status
    DIR/chunks/<law>/<a>-<b>.parquet   flights a..b-1 of one law, written as each chunk finishes
    DIR/results.parquet            all chunks, one row per flight (written at the end)
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd


def write_atomic(path: Path, write) -> None:
    """Call ``write(tmp_path)`` then rename onto ``path``: readers never see a partial file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def json_safe(value: Any) -> Any:
    """A copy of ``value`` for JSON, which has no inf or NaN: non-finite floats become null."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_table(path: Path, table: pd.DataFrame) -> None:
    write_atomic(path, lambda tmp: table.to_parquet(tmp, index=False))


def write_json(path: Path, data: Any) -> None:
    text = json.dumps(data, indent=2, sort_keys=False, default=str)
    write_atomic(path, lambda tmp: tmp.write_text(text + "\n", encoding="utf-8"))


def chunk_path(out: Path, controller: str, start: int, stop: int) -> Path:
    return out / "chunks" / controller / f"{start:09d}-{stop:09d}.parquet"


def read_chunks(out: Path) -> pd.DataFrame:
    """Every finished chunk, in (controller order of the manifest, flight) order. Chunks with
    other columns than the first (written by another build) are a ValueError naming the file:
    one table never mixes two schemas."""
    files = sorted((out / "chunks").glob("*/*.parquet"))
    if not files:
        return pd.DataFrame()
    tables = [pd.read_parquet(f) for f in files]
    for f, t in zip(files, tables):
        if list(t.columns) != list(tables[0].columns):
            extra = sorted(set(t.columns) ^ set(tables[0].columns))
            raise ValueError(
                f"{f}: its columns differ from {files[0].name}'s ({', '.join(extra) or 'order'})"
            )
    return pd.concat(tables, ignore_index=True)


def load_results(path: str | Path) -> pd.DataFrame:
    """The results table of a sweep directory (or a ``results.parquet`` file) as a DataFrame."""
    path = Path(path)
    file = path / "results.parquet" if path.is_dir() else path
    if not file.exists():
        raise FileNotFoundError(f"{file}: no results table (has the sweep finished?)")
    return pd.read_parquet(file)


def load_manifest(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    return json.loads((path / "manifest.json").read_text(encoding="utf-8"))


def unfinished_sweep(folder: str | Path) -> str | None:
    """What to say of a folder whose run has not finished (a sweep with a manifest and chunks
    but no ``results.parquet``; an unfinished sensitivity run or estimate too): how many flights
    it holds of how many, and the command that finishes it; None for any other folder
    (:func:`mfsmc_jax.engine.folders.unfinished`)."""
    from mfsmc_jax.engine.folders import unfinished

    return unfinished(folder)
