"""Margin-search options: a sweep config plus ``--axis``, ``--lo``, ``--hi``, ``--tol`` -> a validated
:class:`MarginSearch` (the search itself: :mod:`mfsmc_jax.engine.margin`).

Every mistake raises :class:`~mfsmc_jax.config.ConfigError` naming the key, the value and what is
allowed, before anything compiles. The rules: the axis is one float parameter (not a static
setting, not a random axis of the config); a law that does not read it is skipped (a note says
so); the config's other grid axes become the points searched, each law on the axes it reads;
``--lo < --hi`` and both valid values of the axis, with every other rule between keys
(:func:`~mfsmc_jax.config.scenario.check_consistency`) holding at both ends; ``--linear`` only
with laws the linear analysis serves. ``max_delay`` is raised to ``--hi`` for a delay search.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mfsmc_jax.config import scenario as cfgmod
from mfsmc_jax.config.errors import ConfigError, require_new_folder
from mfsmc_jax.config.sweep import (
    Sweep,
    apply_sweep_overrides,
    check_axis_applies,
    linearisable,
    sweep_from_table,
)
from mfsmc_jax.params import replace_path

DEFAULT_DIVISIONS = 64  # default tolerance: (B - A) / 64


def n_steps(lo: float, hi: float, tol: float) -> int:
    """Halvings that take a bracket of width ``hi - lo`` to a width of at most ``tol``."""
    ratio = (hi - lo) / tol
    return max(0, math.ceil(math.log2(ratio) - 1e-9))


def dense_values(lo: float, hi: float, tol: float) -> int:
    """Values of a dense grid over ``[lo, hi]`` with spacing at most ``tol``: ceil((B-A)/T) + 1."""
    return math.ceil((hi - lo) / tol - 1e-9) + 1


@dataclasses.dataclass(frozen=True)
class LawPlan:
    """One law's part of a search: its own sweep (the grid of the other axes it reads)."""

    law: str
    sweep: Sweep  # with controllers == (law,)
    unread: tuple[str, ...]  # other grid axes this law does not read (NaN in its rows)

    @property
    def n_points(self) -> int:
        return self.sweep.n_grid


@dataclasses.dataclass(frozen=True)
class MarginSearch:
    """A validated margin search (see :func:`prepare`)."""

    axis: str
    lo: float
    hi: float
    tol: float
    plans: tuple[LawPlan, ...]
    other_axes: tuple[str, ...]  # the config's grid axes other than the search axis, in order
    seeds: int
    linear: bool
    notes: tuple[str, ...]
    raw: Mapping[str, Any]
    overrides: tuple[str, ...]
    source: str | None = None

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(p.law for p in self.plans)

    @property
    def steps(self) -> int:
        return n_steps(self.lo, self.hi, self.tol)

    @property
    def n_points(self) -> int:
        """Grid points over all laws (a law that reads none of the other axes counts once)."""
        return sum(p.n_points for p in self.plans)

    @property
    def dense_flights(self) -> int:
        """Flights a dense grid of the same resolution would need: points x seeds x values."""
        return self.n_points * self.seeds * dense_values(self.lo, self.hi, self.tol)

    @property
    def max_flights(self) -> int:
        """Flights if every point has a crossing: points x seeds x (2 + steps)."""
        return self.n_points * self.seeds * (2 + self.steps)


def _applies(path: str, law: str) -> bool:
    try:
        check_axis_applies(path, (law,))
    except ConfigError:
        return False
    return True


def check_axis(path: str, params=None, value: float = 0.0) -> None:
    """ConfigError unless ``path`` names one float parameter (not a group or a static setting);
    ``value`` (``--lo``) only shows in the message."""
    if path in cfgmod.setting_names():
        raise ConfigError(
            f"--axis {path!r}: a static setting, not a float parameter; allowed: the "
            "dotted path of one float parameter, e.g. delay.input or mfsmc.lam"
        )
    try:
        cfgmod.validate_value(path, value, params)
    except ConfigError as e:
        text = str(e)
        if "out of range" in text or "not a number" in text:
            return  # the path exists; the range is checked on --lo and --hi
        raise ConfigError(f"--axis {text}") from None


def check_range(path: str, lo: float, hi: float, tol: float | None, params=None) -> float:
    """Validate ``--lo``, ``--hi`` and ``--tol``; returns the tolerance (default (B - A)/64)."""
    for option, value in (("--lo", lo), ("--hi", hi)):
        try:
            cfgmod.validate_value(path, value, params)
        except ConfigError as e:
            raise ConfigError(f"{option} {e}") from None
    if not lo < hi:
        raise ConfigError(f"--lo {lo:g} --hi {hi:g}: empty range; allowed: --lo below --hi")
    if tol is None:
        return (hi - lo) / DEFAULT_DIVISIONS
    if not (math.isfinite(tol) and 0 < tol < hi - lo):
        raise ConfigError(
            f"--tol {tol:g}: allowed: a number in (0, {hi - lo:g}), i.e. above 0 and below --hi - --lo"
        )
    return float(tol)


def check_out_dir(out: str | Path) -> None:
    """ConfigError when ``out`` exists and is not an empty folder (nothing is created here)."""
    require_new_folder(out, "a margin search has no --resume")


def prepare(
    raw: Mapping[str, Any],
    axis: str,
    lo: float,
    hi: float,
    tol: float | None = None,
    *,
    overrides: Sequence[str] = (),
    linear: bool = False,
    source: str | None = None,
) -> MarginSearch:
    """Validate a margin search of ``axis`` over ``[lo, hi]`` on a sweep config (the parsed TOML).

    Every mistake raises :class:`ConfigError` naming the key, the value and what is allowed,
    before anything compiles (see the module docstring for the rules).
    """

    def sourced(e: ConfigError) -> ConfigError:
        return ConfigError(f"{source}: {e}" if source else str(e))

    # the sweep.* overrides written into [sweep] once, before the per-law plans (applied again
    # to each law's table they would reset its controllers and grid)
    try:
        raw, scenario_overrides = apply_sweep_overrides(raw, overrides)
    except ConfigError as e:
        raise sourced(e) from None

    def as_sweep(table: Mapping[str, Any]):
        try:
            return sweep_from_table(table, scenario_overrides)
        except ConfigError as e:
            raise sourced(e) from None

    sw_table = raw.get("sweep")
    grid = sw_table.get("grid", {}) if isinstance(sw_table, Mapping) else None
    random = sw_table.get("random", {}) if isinstance(sw_table, Mapping) else None
    if not isinstance(sw_table, Mapping) or not isinstance(grid, Mapping) or not isinstance(random, Mapping):
        as_sweep(raw)  # raises the sweep's own message
        raise ConfigError("sweep: missing table [sweep] (with controllers, seeds, grid, random)")
    # Scenario, controllers, seeds and thresholds, checked as the sweep checks them (no axes).
    base = as_sweep({**raw, "sweep": {**sw_table, "grid": {}, "random": {}}})
    check_axis(axis, base.params, lo)
    if axis in random:
        raise ConfigError(
            f"--axis {axis!r}: a random axis of the config ([sweep.random]); allowed: "
            "a parameter that is fixed per flight (drop it from [sweep.random])"
        )
    notes = []
    if axis in grid:
        notes.append(
            f"note: {axis} is a grid axis of the config; the search replaces it (dropped from the grid)"
        )
    others = tuple(k for k in grid if k != axis)
    laws_all = base.controllers
    for k in others:  # an axis that no law reads: the sweep's error
        if not any(_applies(k, law) for law in laws_all):
            try:
                check_axis_applies(k, laws_all)
            except ConfigError as e:
                raise sourced(e) from None
    plans, skipped = [], []
    for law in laws_all:
        if not _applies(axis, law):
            skipped.append(law)
            continue
        unread = tuple(k for k in others if not _applies(k, law))
        sub = {
            **raw,
            "sweep": {
                **sw_table,
                "controllers": [law],
                "grid": {k: v for k, v in grid.items() if k in others and k not in unread},
            },
        }
        plans.append(LawPlan(law, as_sweep(sub), unread))
    if not plans:
        allowed = [n for n in _controllers() if _applies(axis, n)]
        raise ConfigError(
            f"--axis {axis!r}: applies to none of the controllers "
            f"{', '.join(laws_all)}; allowed for: {', '.join(allowed)}"
        )
    for law in skipped:
        notes.append(f"note: {law} does not read {axis}: skipped")
    for plan in plans:
        if plan.unread:
            notes.append(
                f"note: {plan.law} does not read {', '.join(plan.unread)}: searched once, "
                f"NaN in those columns"
            )
    params = plans[0].sweep.params
    tol = check_range(axis, float(lo), float(hi), tol, params)
    if linear:
        bad = [p.law for p in plans if p.law not in linearisable()]
        if bad:
            raise ConfigError(
                f"--linear: controller {bad[0]!r} cannot be linearised (the linear "
                f"analysis serves the laws that declare linear tags: {', '.join(linearisable())});"
                f" drop {bad[0]!r} from sweep.controllers or leave out --linear"
            )
    max_delay = plans[0].sweep.config.max_delay
    if axis == "delay.input" and hi > max_delay:
        plans = [
            dataclasses.replace(
                p,
                sweep=dataclasses.replace(
                    p.sweep, config=dataclasses.replace(p.sweep.config, max_delay=float(hi))
                ),
            )
            for p in plans
        ]
        notes.append(
            f"note: max_delay raised from {max_delay:g} s to {hi:g} s for this run "
            f"(--hi {hi:g}); the ring-buffer delay line costs nothing extra per tick"
        )
    for plan in plans:
        for value in (lo, hi):
            try:
                cfgmod.check_consistency(
                    replace_path(plan.sweep.params, axis, float(value)), plan.sweep.config
                )
            except ConfigError as e:
                option = "--lo" if value == lo else "--hi"
                raise ConfigError(f"{option} {value:g}: {e}") from None
    seeds = plans[0].sweep.seeds
    return MarginSearch(
        axis,
        float(lo),
        float(hi),
        tol,
        tuple(plans),
        others,
        seeds,
        linear,
        tuple(notes),
        raw,
        tuple(overrides),
        source,
    )


def load(
    path: str | Path,
    axis: str,
    lo: float,
    hi: float,
    tol: float | None = None,
    *,
    overrides: Sequence[str] = (),
    linear: bool = False,
) -> MarginSearch:
    """:func:`prepare` on a sweep config file."""
    raw = cfgmod.read_toml(path, "sweep config")
    return prepare(raw, axis, lo, hi, tol, overrides=overrides, linear=linear, source=str(path))


def _controllers() -> tuple[str, ...]:
    from mfsmc_jax import controllers

    return tuple(controllers.LAWS)
