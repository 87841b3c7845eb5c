"""Config mistakes: the one error type and the one message shape.

Every mistake in a scenario, a sweep config, an override or a command-line option raises
:class:`ConfigError` with ``<key> = <value>: <problem>; allowed: <what is allowed>``; the command
line prints it as one ``error:`` line and exits with status 2.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from mfsmc_jax.params import default_params, leaf_paths


class ConfigError(Exception):
    """A mistake in a scenario or an override; the message names key, value and what is allowed."""


def show_value(value: Any) -> str:
    """A value as it would be written in TOML (short)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, Mapping):
        text = "{" + ", ".join(f"{k} = {show_value(v)}" for k, v in value.items()) + "}"
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(show_value(v) for v in value) + "]"
    else:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def kind_of(value: Any) -> str:
    """What a TOML value is, with its article ("a string")."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        return "an array"
    return f"a {type(value).__name__}"


def fail(path: str, value: Any, problem: str | None, allowed: str) -> ConfigError:
    """``<path> = <value>: <problem>; allowed: <allowed>`` (no problem: ``<value>: allowed: ...``)."""
    said = f"{problem}; allowed" if problem else "allowed"
    return ConfigError(f"{path} = {show_value(value)}: {said}: {allowed}")


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for close matches of ``name``, case-insensitively; else ``''``."""
    candidates = list(candidates)
    lowered = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(name.lower(), list(lowered), n=3, cutoff=0.6)
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(lowered[c]) for c in close) + "?)"


def unknown_key_error(path: str, value: Any, where: str, names: Iterable[str]) -> ConfigError:
    name = path.split(".")[len(where.split(".")) if where else 0]
    names = list(names)
    place = f"in [{where}]" if where else "at the top level"
    hint = did_you_mean(name, names)
    if not where and not hint:  # e.g. 'mass = 0.5' written outside its table
        homes = [p for p in leaf_paths(default_params()) if p.rsplit(".", 1)[-1] == name]
        if homes:
            hint = " (did you mean " + " or ".join(repr(h) for h in homes[:3]) + "?)"
    return fail(path, value, f"unknown key {name!r} {place}{hint}", ", ".join(names))


# The tables that make a sweep config another command's, and that command.
COMMAND_TABLES = {
    "tune": "mfsmc-jax tune FILE --controller LAW --out DIR",
    "falsify": "mfsmc-jax falsify FILE --controller LAW --out DIR",
}


def other_command_error(raw: Mapping[str, Any], command: str = "sweep") -> ConfigError | None:
    """The error for a config of another command (a [tune] or [falsify] table) read by
    ``command``'s loader, naming the command that runs it; None when the tables fit."""
    for table, line in COMMAND_TABLES.items():
        if table in raw and table != command:
            return ConfigError(f"this is a {table} config (it has a [{table}] table); run it with `{line}`")
    return None


def require_new_folder(out: str | Path, why: str) -> None:
    """ConfigError when ``out`` exists and is not an empty folder (nothing is created here);
    ``why`` ends the message (e.g. "a margin search has no --resume")."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"--out {out}: not an empty folder; allowed: a new or empty folder ({why})")
