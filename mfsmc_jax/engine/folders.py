"""What a command's folder is: its kind, the command that continues it, and what differs on
``--resume``.

Every command that writes a folder records its kind (:data:`KINDS`) as ``"kind"`` in the folder's
``manifest.json``, and every command reads it (:func:`refuse_other_kind`) before it writes
anything: a folder of another kind is one ``error:`` line naming that kind and the command that
continues it, and no byte of it changes. Manifests of the previous release have no ``kind``: it
is inferred from the keys they have (:func:`manifest_kind`), and a ``simulate`` folder of that
release (no manifest) from its ``metrics.json`` and ``trace.parquet``.

:func:`setting_changes` says which settings a ``--resume`` changed (the digest of a config says
only *that* it changed): the resolved values the flights read, the ``[sweep]`` table's keys, the
``--set`` overrides.

No JAX, pandas or matplotlib here (NumPy only): the command line calls this before it sets anything up.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mfsmc_jax.config.errors import ConfigError, show_value

KINDS = ("sweep", "estimate", "sensitivity", "margin", "tune", "falsify", "simulate")
# The files a simulate folder holds (the previous release wrote no manifest there).
SIMULATE_FILES = ("metrics.json", "trace.parquet")


def manifest_kind(manifest: Mapping[str, Any]) -> str | None:
    """The kind a manifest records (``kind``, else the ``command`` of estimate and sensitivity),
    else the kind its keys show (a manifest of the previous release); None when nothing fits."""
    for key in ("kind", "command"):
        if manifest.get(key) in KINDS:
            return str(manifest[key])
    keys = set(manifest)
    if {"worst", "objective"} <= keys:
        return "falsify"
    if {"gains", "effort"} <= keys or {"gains", "flights_per_candidate"} <= keys:
        return "tune"
    if {"axis", "bisection_steps"} <= keys:
        return "margin"
    if {"chunk_size", "n_flights"} <= keys:  # sensitivity's has them too, and its "command"
        return "sweep"
    return None


def read_manifest(folder: str | Path) -> dict[str, Any] | None:
    """``folder/manifest.json`` as a dict; None when there is none or it is not a JSON object."""
    path = Path(folder) / "manifest.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def folder_kind(folder: str | Path) -> str | None:
    """The kind of the folder ``folder`` (:data:`KINDS`), None for a folder no command made
    (or none at all)."""
    path = Path(folder)
    if not path.is_dir():
        return None
    manifest = read_manifest(path)
    if manifest is not None:
        return manifest_kind(manifest)
    if all((path / name).is_file() for name in SIMULATE_FILES):
        return "simulate"
    return None


def _options(manifest: Mapping[str, Any], names: Sequence[tuple[str, str]]) -> str:
    """`` --opt value`` for each (manifest key, option) the manifest has, then its ``--set``s."""
    words = [f" {option} {manifest[key]}" for key, option in names if manifest.get(key) is not None]
    sets = [str(s) for s in manifest.get("overrides", []) or []]
    words += [" --set " + " ".join(f"'{s}'" if " " in s else s for s in sets)] if sets else []
    return "".join(words)


def continue_advice(folder: str | Path, kind: str, manifest: Mapping[str, Any] | None = None) -> str:
    """What continues (or redraws) a folder of ``kind``: ``"continue it with: mfsmc-jax ..."``,
    or, for the kinds that have no ``--resume``, what to do instead."""
    m = manifest if manifest is not None else (read_manifest(folder) or {})
    out = str(folder)
    if kind == "sweep":
        if (Path(folder) / "results.parquet").is_file():
            return f"draw it with: mfsmc-jax plot {out}"
        return f"continue it with: mfsmc-jax sweep --resume --out {out}"
    if kind == "estimate":
        opts = _options(
            m,
            (
                ("controller", "--controller"),
                ("method", "--method"),
                ("budget", "--budget"),
                ("target_cov", "--target-cov"),
                ("seed", "--seed"),
            ),
        )
        return f"continue it with: mfsmc-jax estimate CONFIG.toml{opts} --out {out} --resume"
    if kind == "sensitivity":
        opts = _options(m, (("controller", "--controller"), ("budget", "--budget"), ("seed", "--seed")))
        return f"continue it with: mfsmc-jax sensitivity CONFIG.toml{opts} --out {out} --resume"
    if kind == "simulate":
        return f"only `mfsmc-jax simulate ... --out {out}` writes it (anew)"
    return f"{kind} has no --resume: `mfsmc-jax {kind}` made it; give another --out"


def other_kind_error(folder: str | Path, command: str) -> ConfigError | None:
    """The error for ``command`` given a folder of another kind; None when it is of ``command``'s
    kind or of none."""
    kind = folder_kind(folder)
    if kind is None or kind == command:
        return None
    article = "an" if kind[0] in "aeiou" else "a"
    return ConfigError(f"{folder} is {article} {kind} folder; {continue_advice(folder, kind)}")


def refuse_other_kind(folder: str | Path | None, command: str) -> None:
    """ConfigError when ``folder`` is a folder of another kind than ``command``'s (reads only)."""
    if folder is None:
        return
    error = other_kind_error(folder, command)
    if error is not None:
        raise error


def count_chunk_flights(folder: str | Path) -> int:
    """The flights in ``folder/chunks/<law>/FIRST-END.parquet`` files (sweep and sensitivity)."""
    done = 0
    for f in (Path(folder) / "chunks").glob("*/*.parquet"):
        first, _, end = f.stem.partition("-")
        if first.isdigit() and end.isdigit():
            done += int(end) - int(first)
    return done


def unfinished(folder: str | Path) -> str | None:
    """What to say of a folder whose run has not finished (a sweep without ``results.parquet``, a
    sensitivity run without ``sobol.parquet``, an estimate without ``estimate.json``): how many
    flights it holds of how many, and the command that finishes it; None otherwise."""
    path = Path(folder)
    manifest = read_manifest(path)
    if manifest is None:
        return None
    kind = manifest_kind(manifest)
    done_file = {"sweep": "results.parquet", "sensitivity": "sobol.parquet", "estimate": "estimate.json"}
    if kind not in done_file or (path / done_file[kind]).is_file():
        return None
    advice = continue_advice(folder, kind, manifest)
    if kind == "estimate":
        saved = manifest.get("flights_done")
        said = f"{saved} flights saved" if isinstance(saved, int) else "flights saved"
        return f"an unfinished estimate ({said}, no estimate.json yet); {advice}"
    try:
        total = int(manifest["n_flights"])
    except (KeyError, TypeError, ValueError):
        return None
    what = "sweep" if kind == "sweep" else "sensitivity run"
    return f"an unfinished {what} ({count_chunk_flights(path)} of {total} flights saved); " + (
        advice.replace("continue it with", "finish it with") if kind == "sweep" else advice
    )


# --------------------------------------------------------------------------------------------
# What a --resume changed


def _flat(table: Any, prefix: str = "") -> dict[str, Any]:
    """A nested table as ``{dotted key: leaf value}``."""
    if not isinstance(table, Mapping) or (prefix and not table):
        return {prefix.rstrip("."): table} if prefix else {}
    flat: dict[str, Any] = {}
    for key, value in table.items():
        flat.update(_flat(value, f"{prefix}{key}."))
    return flat


def _resolved(manifest: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The resolved values (:meth:`~mfsmc_jax.config.sweep.Sweep.resolved`) of the sweep a
    manifest describes: rebuilt from its config and overrides, else its build record's."""
    from mfsmc_jax.config.sweep import sweep_from_table

    try:
        return sweep_from_table(manifest["config"], tuple(manifest.get("overrides", ()))).resolved()
    except (ConfigError, KeyError, TypeError, ValueError):
        build = manifest.get("build")
        resolved = build.get("resolved") if isinstance(build, Mapping) else None
        return resolved if isinstance(resolved, Mapping) else None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _said(value: Any, single: bool = False) -> str:
    """A value as a message shows it; ``single``: a float32 parameter, by its shortest repr."""
    if value is _ABSENT:
        return "not set"
    if single and isinstance(value, float):
        return str(np.float32(value))
    return show_value(value)


_ABSENT = object()


def setting_changes(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """What differs between the configs of two manifests (``old``: the folder's, ``new``: the run
    now; each with ``config`` and ``overrides``), as ``"KEY differs (A in the folder, B now)"``:
    first the resolved values the flights read (a parameter by its dotted path, a setting of
    the scenario), then the keys of the ``[sweep]`` table (``chunk_size`` aside: the numbers do
    not depend on it), then any other key of the config; when only the ``--set`` list differs
    (to the same values), that."""
    changes: list[str] = []

    def compare(
        a: Mapping[str, Any], b: Mapping[str, Any], skip: Sequence[str] = (), single: bool = False
    ) -> None:
        for key in sorted(set(a) | set(b)):
            x, y = a.get(key, _ABSENT), b.get(key, _ABSENT)
            if key not in skip and not _same(x, y):
                changes.append(f"{key} differs ({_said(x, single)} in the folder, {_said(y, single)} now)")

    was, now = _resolved(old), _resolved(new)
    if was is not None and now is not None:
        compare(dict(was.get("params", {})), dict(now.get("params", {})), single=True)
        laws = sorted(set(was.get("config", {})) & set(now.get("config", {})))
        for law in laws[:1]:  # the laws share every setting but the controller
            compare(dict(was["config"][law]), dict(now["config"][law]), skip=("controller",))
    flat_old, flat_new = _flat(old.get("config", {})), _flat(new.get("config", {}))
    sweep_keys = {k for k in set(flat_old) | set(flat_new) if k.startswith("sweep.")}
    compare(
        {k: v for k, v in flat_old.items() if k in sweep_keys},
        {k: v for k, v in flat_new.items() if k in sweep_keys},
        skip=("sweep.chunk_size",),
    )
    if not changes:  # a scenario key the resolved values do not show (or none could be rebuilt)
        compare(
            {k: v for k, v in flat_old.items() if k not in sweep_keys},
            {k: v for k, v in flat_new.items() if k not in sweep_keys},
        )
    sets_old, sets_new = list(old.get("overrides", []) or []), list(new.get("overrides", []) or [])
    if not changes and sets_old != sets_new:
        changes.append(
            f"the --set overrides differ ({sets_old or 'none'} in the folder, {sets_new or 'none'} now)"
        )
    return changes


def changes_message(out: str | Path, changes: Sequence[str], old: Mapping[str, Any], most: int = 3) -> str:
    """The one line of a refused ``--resume``: the first ``most`` changes, and the ``--set`` the
    folder was started with."""
    more = f" and {len(changes) - most} more" if len(changes) > most else ""
    sets = [str(s) for s in old.get("overrides", []) or []]
    started = f" (it was started with --set {' '.join(sets)})" if sets else ""
    return (
        f"--resume {out}: {'; '.join(changes[:most])}{more}; allowed: the config and --set options "
        f"that started it{started}, or a new --out"
    )


def refuse_changed_plugins(
    out: Any, old: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]
) -> None:
    """ConfigError (one line) when a folder's recorded plugins ``old`` differ from ``new``: one
    folder must not mix the flights of two versions of a law."""
    from mfsmc_jax.controllers import plugins  # the package's laws (JAX): only when resuming

    moved = plugins.provenance_changes(old, new)
    if moved:
        raise ConfigError(
            f"--resume {out}: a plugin law changed since the run started ({'; '.join(moved)}); allowed: "
            f"resume with the plugin source that started it, or start anew in another folder (--out NEW_DIR)"
        )
