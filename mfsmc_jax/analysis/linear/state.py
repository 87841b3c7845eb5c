"""The linear state: which leaves of the closed-loop carry are coordinates, and in which channel.

Every leaf of :class:`~mfsmc_jax.flight.closed_loop.Carry` is tagged with a
:class:`~mfsmc_jax.controllers.common.Linear` (its role: coordinate, delay line, constant, output,
derived), found by its path in the carry: the flight's components by :func:`_flight_entries`
below, the controller's state by the tags its law declares (``ControlLaw.linear``), so a new law
needs no change here. Coordinates are grouped by channel (z, phi, theta, psi) and keep the order
of their entries within a channel. Two flight-only roles: the rotor thrusts T1..T4 and the
plant's delay line are coordinates in U-coordinates (``plant.mix``, inverse ``plant.unmix``).

A delay line is flattened newest first (``plant.delay_ordered``) and written back with
``head = 0`` (``buf[(0 - j) % n] = row j``), so the state is the same map every period; its
first ``rows`` rows are coordinates (the plant's: every row the simulator can read, n - 1; a
law's: ``model_rows``).
"""

from __future__ import annotations

import re
from functools import cache
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax import controllers
from mfsmc_jax.controllers.common import (
    CONSTANT,
    COORDINATE,
    DERIVED,
    LINE,
    OUTPUT,
    Linear,
    coordinate,
    derived,
)
from mfsmc_jax.flight import closed_loop, plant, sensors
from mfsmc_jax.flight.plant import Inputs
from mfsmc_jax.names import DOFS
from mfsmc_jax.params import SimConfig

CHANNELS = DOFS
SUPPORTED = tuple(name for name, law in controllers.LAWS.items() if law.linear is not None)
# the controlled degree of freedom of each channel, in plant coordinates (the loop's targets)
TARGETS = {
    "z": ("plant.z", "plant.zd"),
    "phi": ("plant.phi", "plant.phid"),
    "theta": ("plant.theta", "plant.thetad"),
    "psi": ("plant.psi", "plant.psid"),
}
U_ROTORS = "u_rotors"  # the plant's T1..T4 as the four coordinates U1..U4
U_LINE = "u_line"  # the plant's delay line of rotor thrusts, rows in U-coordinates

Path = tuple[str | int, ...]


class Entry(NamedTuple):
    """One tagged subtree of the carry: its ``path``, canonical ``key`` (a coordinate's label,
    a line's label prefix) and tag."""

    path: Path
    key: str
    tag: Linear


class Piece(NamedTuple):
    """A run of coordinates: ``key`` of the canonical dict, an element (``index``) or the first
    ``rows`` rows of column ``col`` of a delay line read at the Params path ``delay``
    (``frozen``: never propagated)."""

    channel: int
    key: str
    index: int | None = None
    col: int | None = None
    rows: int = 0
    delay: str = ""
    frozen: bool = False

    @property
    def size(self) -> int:
        return self.rows if self.col is not None else 1


class Layout(NamedTuple):
    """The flat linear state: coordinates grouped by channel (z, phi, theta, psi, in order)."""

    pieces: tuple[Piece, ...]
    labels: tuple[str, ...]
    channels: np.ndarray  # channel index of each coordinate
    slices: tuple[slice, ...]  # the coordinates of each channel
    entries: tuple[Entry, ...] = ()  # every tagged subtree of the carry

    @property
    def size(self) -> int:
        return len(self.labels)


# --------------------------------------------------------------------------------------------
# Paths


def parse_path(text: str) -> Path:
    """``"est.smd[2]"`` -> ``("est", "smd", 2)``."""
    return tuple(int(i) if i else a for a, i in re.findall(r"(\w+)|\[(\d+)\]", text))


def path_text(path: Path) -> str:
    """``("est", "smd", 2)`` -> ``"est.smd[2]"`` (inverse of :func:`parse_path`)."""
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".")


def _key(k) -> str | int:
    if isinstance(k, jax.tree_util.SequenceKey):
        return k.idx
    if isinstance(k, jax.tree_util.GetAttrKey):
        return k.name
    raise TypeError(f"linear analysis: unsupported pytree key {k!r} in a law's tags")


def get_path(tree, path: Path) -> Any:
    for k in path:
        tree = tree[k] if isinstance(k, int) else getattr(tree, k)
    return tree


def set_path(tree, path: Path, value) -> Any:
    """A copy of ``tree`` (NamedTuples and tuples) with the subtree at ``path`` replaced."""
    if not path:
        return value
    k, rest = path[0], path[1:]
    if isinstance(k, int):
        items = list(tree)
        items[k] = set_path(items[k], rest, value)
        return tuple(items)
    return tree._replace(**{k: set_path(getattr(tree, k), rest, value)})


# --------------------------------------------------------------------------------------------
# The entries: the flight's, then the law's


def law_tags(config: SimConfig):
    """The tags of ``config.controller`` (ValueError where it has none: hosm, unknown names)."""
    name = config.controller
    law = controllers.LAWS.get(name)
    if law is None:
        raise ValueError(f"linear analysis: unknown controller {name!r}")
    if law.linear is None:
        why = law.not_linear or "declares no linear-analysis tags (ControlLaw.linear)"
        use = f"{', '.join(SUPPORTED[:-1])} or {SUPPORTED[-1]}"
        raise ValueError(f"linear analysis: controller {name!r} is {why}; use {use}")
    return law.linear(config)


def _flight_entries(config: SimConfig) -> list[Entry]:
    """The flight components' tags, in layout order within each channel: the plant's rigid body
    (less x, y: they feed nothing back and would only add eigenvalues at exactly 1), rotors and
    delay line in U-coordinates, the held sensor values, the estimator's states, the metrics
    accumulators (an output), the carried sines and cosines (derived) and the reference filter's
    state (a constant: it lies on the reference path, not in the loop; at rest on a hover)."""
    Z, PHI, TH, PSI = range(4)
    out: list[Entry] = []

    def add(path: str, tag: Linear, key: str = "") -> None:
        out.append(Entry(parse_path(path), key or path, tag))

    for c, names in (
        (Z, ("z", "zd")),
        (PHI, ("phi", "phid", "yd")),
        (TH, ("theta", "thetad", "xd")),
        (PSI, ("psi", "psid")),
    ):
        for name in names:
            add(f"plant.{name}", coordinate(c))
    add("plant.x", Linear(CONSTANT))
    add("plant.y", Linear(CONSTANT))
    add("plant", Linear(U_ROTORS), "plant.U")
    add("delay", Linear(U_LINE, delay="delay.input"), "plant.delay")
    add("trig", derived(lambda c: plant.trig(c.plant)))
    held_channel = {"gyro_phi": PHI, "gyro_theta": TH, "gyro_psi": PSI, "acc_x": TH, "acc_y": PHI}
    held_channel |= {"acc_z": Z, "mag_psi": PSI, "sonar": Z}
    for f in sensors.Measurement._fields:
        add(f"held.{f}", coordinate(held_channel[f]))
    add("est.alt", coordinate(Z))
    for c, f in enumerate(("phi", "theta", "psi"), start=1):
        add(f"est.{f}", coordinate(c))
    for c, f in enumerate(("acc_phi", "acc_theta", "acc_psi"), start=1):
        add(f"est.{f}", coordinate(c))
    for c, dof in enumerate(("phi", "theta", "psi"), start=1):
        add(f"est.gyro_prev[{c - 1}]", coordinate(c), f"est.gyro_prev.{dof}")
    for i in range(config.smd_order + 1):
        add(f"est.smd[{i}]", coordinate(Z))
    add("acc", Linear(OUTPUT))
    add("pref", Linear(CONSTANT))  # the reference filter: a reference path, outside the loop
    return out


def _law_entries(config: SimConfig) -> list[Entry]:
    is_tag = lambda t: isinstance(t, Linear)  # noqa: E731
    flat, _ = jax.tree_util.tree_flatten_with_path(law_tags(config), is_leaf=is_tag)
    out = []
    for kp, tag in flat:
        path = tuple(_key(k) for k in kp)
        label = "ctrl." + (tag.label or path_text(path))
        out.append(Entry(("ctrl", *path), label, tag))
    return out


@cache
def entries(config: SimConfig) -> tuple[Entry, ...]:
    """Every tagged subtree of the carry of ``config``: the flight's, then the law's."""
    return tuple(_flight_entries(config) + _law_entries(config))


@cache
def layout(config: SimConfig, rows: int | None = None, model_rows: int | None = None) -> Layout:
    """Coordinates of the linear state for ``config``; ``rows``/``model_rows``: delay-line rows
    kept of the plant's line and of the law's lines (default all that can be read, n - 1)."""
    ents = entries(config)
    n = config.buffer_len
    rows = n - 1 if rows is None else rows
    model_rows = n - 1 if model_rows is None else model_rows
    per: list[list[tuple[Piece, list[str]]]] = [[] for _ in CHANNELS]
    for e in ents:
        t = e.tag
        if t.role == COORDINATE:
            per[t.channel].append((Piece(t.channel, e.key), [e.key]))
        elif t.role == U_ROTORS:
            for c in range(4):
                per[c].append((Piece(c, e.key, c), [f"{e.key}{c + 1}"]))
        elif t.role in (LINE, U_LINE):
            nrows = rows if t.role == U_LINE else model_rows
            for c in range(4):
                labels = [f"{e.key}[{j}].U{c + 1}" for j in range(nrows)]
                per[c].append((Piece(c, e.key, None, c, nrows, t.delay, t.frozen), labels))
    pieces, labels, chans, slices, start = [], [], [], [], 0
    for c in range(4):
        for piece, labs in per[c]:
            pieces.append(piece)
            labels += labs
            chans += [c] * len(labs)
        slices.append(slice(start, len(labels)))
        start = len(labels)
    return Layout(tuple(pieces), tuple(labels), np.array(chans), tuple(slices), ents)


# --------------------------------------------------------------------------------------------
# Canonical state: the carry's coordinates by key, and back


def _mixed_rows(line: plant.DelayLine, qp) -> jnp.ndarray:
    rows = plant.delay_ordered(line)  # (n, 4) rotor thrusts, newest first
    return jnp.stack(plant.mix(plant.Rotors(*rows.T), qp), axis=1)


def _ring(rows: jnp.ndarray) -> plant.DelayLine:
    """Newest-first rows back into a ring buffer with head 0: ``buf[(0 - j) % n] = row j``."""
    n = rows.shape[0]
    return plant.DelayLine(rows[(-jnp.arange(n)) % n], jnp.zeros((), jnp.int32))


def to_canonical(c: closed_loop.Carry, p, lay: Layout) -> dict[str, jnp.ndarray]:
    """The carry's coordinates by key: scalars, the rotors' (4,) U1..U4, lines' (n, 4) rows
    newest first (the plant's in U-coordinates)."""
    d: dict[str, jnp.ndarray] = {}
    for e in lay.entries:
        role, v = e.tag.role, get_path(c, e.path)
        if role == COORDINATE:
            d[e.key] = v
        elif role == U_ROTORS:
            d[e.key] = jnp.stack(plant.mix(plant.rotors(v), p.plant))
        elif role == U_LINE:
            d[e.key] = _mixed_rows(v, p.plant)
        elif role == LINE:
            d[e.key] = plant.delay_ordered(v)
    return d


def from_canonical(d: dict, tmpl: closed_loop.Carry, p, lay: Layout) -> closed_loop.Carry:
    """Inverse of :func:`to_canonical`; constants and outputs from ``tmpl``, derived leaves
    recomputed."""
    c: Any = tmpl
    for e in lay.entries:
        role = e.tag.role
        if role == COORDINATE:
            c = set_path(c, e.path, d[e.key])
        elif role == U_ROTORS:
            T = plant.unmix(Inputs(*d[e.key]), p.plant)
            c = set_path(c, e.path, get_path(c, e.path)._replace(**T._asdict()))
        elif role == U_LINE:
            c = set_path(c, e.path, _ring(jnp.stack(plant.unmix(Inputs(*d[e.key].T), p.plant), axis=1)))
        elif role == LINE:
            c = set_path(c, e.path, _ring(d[e.key]))
    for e in lay.entries:
        if e.tag.role == DERIVED and e.tag.derive is not None:
            owner = e.path[:1] if e.path[0] == "ctrl" else ()
            c = set_path(c, e.path, e.tag.derive(get_path(c, owner)))
    return c


def check_covered(c: closed_loop.Carry, lay: Layout) -> None:
    """Every leaf of the carry lies under a tagged path (ValueError naming the first that does
    not: a law's tags that miss part of its state)."""
    tagged = {e.path for e in lay.entries}
    for kp, _ in jax.tree_util.tree_flatten_with_path(c)[0]:
        path = tuple(_key(k) for k in kp)
        if not any(path[:i] in tagged for i in range(len(path) + 1)):
            raise ValueError(f"linear analysis: the carry's leaf {path_text(path)!r} has no tag")


def without_outputs(c, lay: Layout):
    """The carry with every output subtree (metrics, diagnostics) replaced by None."""
    for e in lay.entries:
        if e.tag.role == OUTPUT:
            c = set_path(c, e.path, None)
    return c


def with_first_step(c0, c1, lay: Layout):
    """``c0`` with the law's ``first_step`` leaves taken from ``c1``; None if it has none."""
    first = [e for e in lay.entries if e.tag.first_step]
    for e in first:
        c0 = set_path(c0, e.path, get_path(c1, e.path))
    return c0 if first else None


def flatten(d: dict, lay: Layout) -> jnp.ndarray:
    parts = []
    for pc in lay.pieces:
        v = d[pc.key]
        if pc.col is not None:
            parts.append(v[: pc.rows, pc.col])
        elif pc.index is not None:
            parts.append(v[pc.index][None])
        else:
            parts.append(jnp.reshape(v, (1,)))
    return jnp.concatenate(parts)


def unflatten(x: jnp.ndarray, lay: Layout, tmpl: dict) -> dict:
    """Write the coordinates into a copy of the canonical dict ``tmpl`` (delay rows that are
    not coordinates keep the template's values: no period reads them)."""
    d = dict(tmpl)
    i = 0
    for pc in lay.pieces:
        k = pc.size
        if pc.col is not None:
            d[pc.key] = d[pc.key].at[: pc.rows, pc.col].set(x[i : i + k])
        elif pc.index is not None:
            d[pc.key] = d[pc.key].at[pc.index].set(x[i])
        else:
            d[pc.key] = x[i]
        i += k
    return d
