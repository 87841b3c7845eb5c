"""The period map's Jacobian at the trim: one jitted, vmapped kernel per configuration.

The map ``F`` is one sensor period, ``P`` control ticks of
:func:`~mfsmc_jax.flight.closed_loop.make_tick` (noise off, the differentiator's linear stand-in)
on the flat linear state of :mod:`.state`; it is linearised by forward mode in float64 (inside
``jax.enable_x64``). Per flight the kernel returns the state ``x`` (N,), ``r = F(x) - x`` (N,),
``residual = max |r|``, the four channel blocks ``dF/dx`` (N_c, N_c) and the cross-channel
coupling; ``mode="full"`` adds the full (N, N) matrices (``docs/model.md`` §7).
"""

from __future__ import annotations

import math
from functools import cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax.analysis.linear.modes import ChannelModes, channel_modes
from mfsmc_jax.analysis.linear.period import check_period, sensor_period
from mfsmc_jax.analysis.linear.stand_in import stand_in
from mfsmc_jax.analysis.linear.state import (
    CHANNELS,
    Layout,
    check_covered,
    flatten,
    from_canonical,
    get_path,
    law_tags,
    layout,
    parse_path,
    to_canonical,
    unflatten,
    without_outputs,
)
from mfsmc_jax.analysis.linear.trim import solve_trim, start_carry, trim_params
from mfsmc_jax.controllers.common import LINE, Linear
from mfsmc_jax.flight import closed_loop, plant
from mfsmc_jax.params import Params, SimConfig

# The kernels run briefly and compile long: XLA's backend optimisation level 0 compiles faster
# and runs slower (benchmarks/linear_cost.py --xla-default compares). Clear it for big batches.
COMPILER_OPTIONS = {"xla_backend_optimization_level": 0}


def _period_map(tick, k0: int, period: int, lay: Layout, tmpl_carry, tmpl_canon, p):
    """x -> flat state after ``period`` ticks from tick ``k0`` (a multiple of the period)."""
    acc0 = tmpl_carry.acc

    def body(c, k):
        nxt, _ = tick(c._replace(acc=acc0), k)
        return without_outputs(nxt, lay), None

    def F(x):
        c = from_canonical(unflatten(x, lay, tmpl_canon), tmpl_carry, p, lay)
        c, _ = jax.lax.scan(body, without_outputs(c, lay), k0 + jnp.arange(period))
        return flatten(to_canonical(c, p, lay), lay)

    return F


def _line_pieces(lay: Layout, config: SimConfig, period: int, p: Params):
    """For each delay-line piece: (offset in x, rows, m, kind) with kind "shift" (rows that no
    tick of the period reads move down by ``period`` rows), "frozen" (a line the law never
    propagates: identity) or "dense" (short lines: every row by JVP)."""
    out, i = [], 0
    for pc in lay.pieces:
        if pc.col is not None:
            m = plant.delay_split(get_path(p, parse_path(pc.delay)), config.dt)[0]
            m = jnp.clip(m, 0, config.buffer_len - 2).astype(jnp.int32)
            if pc.frozen:
                kind = "frozen"
            else:
                kind = "shift" if pc.rows > period + 1 else "dense"
            out.append((i, pc.rows, m, kind))
        i += pc.size
    return out


def _structured_jacobian(F, x, lay: Layout, config: SimConfig, period: int, p: Params, full: bool = False):
    """``F(x)``, the channel blocks of ``dF/dx`` and the coupling, by forward mode with the
    delay lines' known structure (and the full matrix with ``full``).

    A delay-line row j that the period does not read (the ticks read rows ``m - i - 1`` and
    ``m - i`` of the state, i = 0..P-1, so all rows outside ``[m - P, m]``) only moves to row
    ``j + P``: its column is a unit vector (or nothing, past the rows kept). Only the
    ``P + 1`` read rows of each line column and the other coordinates take a JVP, so the cost
    hardly grows with the delay line (``tests/test_linear.py`` checks it against ``jacfwd``).
    The blocks are assembled per channel, never the full N x N matrix (unless ``full``).
    """
    N = lay.size
    lines = _line_pieces(lay, config, period, p)
    in_line = np.zeros(N, bool)
    for o, R, _, _ in lines:
        in_line[o : o + R] = True
    per_ch: list[list] = [[] for _ in CHANNELS]  # JVP columns (global indices) per channel
    unit: list[list] = [[] for _ in CHANNELS]  # (dst, src) global indices of unit entries
    for c, s in enumerate(lay.slices):
        idx = np.arange(s.start, s.stop)
        per_ch[c].append(jnp.asarray(idx[~in_line[idx]], jnp.int32))
    for o, R, m, kind in lines:
        c = int(lay.channels[o])
        j = jnp.arange(R)
        if kind == "dense":
            per_ch[c].append(jnp.asarray(o + np.arange(R), jnp.int32))
        elif kind == "frozen":
            unit[c].append((o + j, o + j))
        else:
            read = (j >= m - period) & (j <= m)
            moves = ~read & (j + period < R)
            unit[c].append((jnp.where(moves, o + j + period, N), o + j))  # N: dropped
            rows = jnp.clip(m - period + jnp.arange(period + 1), 0, R - 1)
            per_ch[c].append((o + rows).astype(jnp.int32))
    cols_c = [jnp.concatenate(v) for v in per_ch]
    cols = jnp.concatenate(cols_c)
    basis = jax.nn.one_hot(cols, N, dtype=x.dtype)
    fx, out = jax.vmap(lambda t: jax.jvp(F, (x,), (t,)), out_axes=(None, 1))(basis)
    ch = jnp.asarray(lay.channels)
    blocks, start, cross, big = [], 0, jnp.zeros((), x.dtype), jnp.max(jnp.abs(out))
    for c, s in enumerate(lay.slices):
        k = cols_c[c].shape[0]
        oc = out[:, start : start + k]
        start += k
        cross = jnp.maximum(cross, jnp.max(jnp.where((ch != c)[:, None], jnp.abs(oc), 0.0)))
        n_c = s.stop - s.start
        B = jnp.zeros((n_c, n_c), x.dtype)
        for dst, src in unit[c]:
            B = B.at[dst - s.start, src - s.start].set(1.0, mode="drop")
            big = jnp.maximum(big, 1.0)
        blocks.append(B.at[:, cols_c[c] - s.start].set(oc[s]))
    res = {"blocks": tuple(blocks), "coupling": cross / big}
    if full:
        J = jnp.zeros((N, N), x.dtype)
        for c in range(4):
            for dst, src in unit[c]:
                J = J.at[dst, src].set(1.0, mode="drop")
        res["J"] = J.at[:, cols].set(out)
    return fx, res


def _flight(p: Params, x_in, use_x, config: SimConfig, period: int, lay: Layout, mode: str):
    """Per flight (scalar float64 params): the period map's Jacobian at a state.

    The state is ``x_in`` where ``use_x``, else the start of the trim (:func:`.trim.start_carry`).
    Returns the state ``x``, ``r = F(x) - x`` and ``residual = max |r|`` of the stand-in map,
    the channel blocks and the coupling; with ``mode="full"`` also the full matrices (structured,
    dense ``jacfwd``, and plain: the real differentiator) and the real map's residual.
    """
    pt = trim_params(p)
    key = jax.random.key(0)  # unused: the trim has no noise (noise_scale = 0), so none is drawn
    tick_lin = closed_loop.make_tick(
        pt, key, config, differentiator=stand_in(p, config.smd_order), noise_free=True
    )
    c1 = start_carry(pt, config, lay)
    check_covered(c1, lay)
    canon = to_canonical(c1, pt, lay)
    x = jnp.where(use_x, x_in, flatten(canon, lay))
    k0 = period  # any multiple of the period: the same sampling pattern
    F_lin = _period_map(tick_lin, k0, period, lay, c1, canon, pt)
    fx, jac = _structured_jacobian(F_lin, x, lay, config, period, p, full=mode == "full")
    out = {"x": x, "r": fx - x, "residual": jnp.max(jnp.abs(fx - x)), **jac}
    if mode == "full":
        F_real = _period_map(
            closed_loop.make_tick(pt, key, config, noise_free=True), k0, period, lay, c1, canon, pt
        )
        out["residual_real"] = jnp.max(jnp.abs(F_real(x) - x))
        out["J_plain"] = jax.jacfwd(F_real)(x)
        out["J_dense"] = jax.jacfwd(F_lin)(x)
    return out


@cache
def _kernel(config: SimConfig, period: int, rows: int, model_rows: int, mode: str):
    lay = layout(config, rows, model_rows)
    fn = jax.vmap(lambda p, x, u: _flight(p, x, u, config, period, lay, mode))
    return jax.jit(fn, compiler_options=COMPILER_OPTIONS), lay


# --------------------------------------------------------------------------------------------
# Host side


def _as_batch(params: Params, batched: bool) -> tuple[Params, int]:
    if not batched:
        params = jax.tree.map(lambda v: np.asarray(v, np.float64)[None], params)
    else:
        params = jax.tree.map(lambda v: np.asarray(v, np.float64), params)
        shapes = {np.shape(v) for v in jax.tree.leaves(params)}
        if len(shapes) != 1 or len(next(iter(shapes))) != 1:
            raise ValueError(f"batched params need one leading axis on every leaf, got {shapes}")
    return params, int(jax.tree.leaves(params)[0].shape[0])


def _whole_ticks(delay: np.ndarray | float, dt: float, n: int) -> int:
    """The largest ``m = floor(d / T)`` of the batch, as ``plant.delay_split`` computes it."""
    m = np.floor(np.asarray(delay, np.float64) / dt + 1e-6)
    return int(np.clip(np.max(m), 0, n - 2))


def _law_line_delays(config: SimConfig) -> list[str]:
    """The Params paths of the delays the law's lines are read at."""
    tags = jax.tree.leaves(law_tags(config), is_leaf=lambda t: isinstance(t, Linear))
    return [t.delay for t in tags if t.role == LINE]


def _setup(params: Params, config: SimConfig, batched: bool):
    delays = _law_line_delays(config)  # refuses a law without tags first
    pb, nb = _as_batch(params, batched)
    sp = pb.sensors
    rates = np.unique(
        np.concatenate([np.ravel(getattr(sp, f"{s}_rate")) for s in ("gyro", "acc", "mag", "sonar")])
    )
    period = sensor_period(rates, config.control_rate)
    check_period(rates, config.control_rate, period)
    n = config.buffer_len
    # The plant's line: every row the simulator can read (n - 1), one kernel per config: the
    # structured Jacobian makes unread rows cheap. The law's lines (model.delay, rarely swept):
    # the rows this batch reads, rounded up to a power of two >= 8.
    rows = n - 1
    m = max((_whole_ticks(get_path(pb, parse_path(d)), config.dt, n) for d in delays), default=0)
    model_rows = min(n - 1, max(8, 2 ** math.ceil(math.log2(m + 1))))
    return pb, nb, period, rows, model_rows


def _evaluate(params: Params, config: SimConfig, batched: bool, mode: str):
    pb, nb, period, rows, model_rows = _setup(params, config, batched)
    with jax.enable_x64(True):
        fn, lay = _kernel(config, period, rows, model_rows, mode)
        out = solve_trim(fn, lay, pb, nb)
    return out, lay, period


class Monodromy(NamedTuple):
    """Full monodromy matrices at the trim (leading batch axis unless ``batched=False``)."""

    J: np.ndarray  # (N, N) with the differentiator's stand-in, structured (what analyse uses)
    J_dense: np.ndarray  # the same by plain jax.jacfwd (a check of the structure)
    J_plain: np.ndarray  # with the real differentiator: non-finite (docs/model.md)
    x: np.ndarray  # (N,) the trim state
    residual: np.ndarray  # max |F(x) - x| of the stand-in map (lin_residual)
    residual_real: np.ndarray  # the same with the real differentiator
    layout: Layout
    period: int


def monodromy(params: Params, config: SimConfig, *, batched: bool = True) -> Monodromy:
    """The full monodromy matrices at the trim, for inspection and tests (small configs: the
    dense Jacobians are N x N and take N JVPs each)."""
    out, lay, period = _evaluate(params, config, batched, "full")
    keys = ("J", "J_dense", "J_plain", "x", "residual", "residual_real")
    vals = [np.asarray(out[k]) for k in keys]
    if not batched:
        vals = [v[0] for v in vals]
    return Monodromy(*vals, lay, period)


class Linearisation(NamedTuple):
    """The analysis kernel's output for a batch: the trim and the channel blocks."""

    blocks: tuple[np.ndarray, ...]  # per channel (z, phi, theta, psi): (batch, N_c, N_c)
    x: np.ndarray  # (batch, N) trim states, coordinates as ``layout.labels``
    residual: np.ndarray  # (batch,) lin_residual
    coupling: np.ndarray  # (batch,) lin_coupling
    layout: Layout
    period: int
    dt: float

    def modes(self, b: int = 0) -> list[ChannelModes]:
        """:class:`~.modes.ChannelModes` of flight ``b``, per channel."""
        return [channel_modes(self.blocks[c][b], self.layout, c) for c in range(len(CHANNELS))]


def linearise(params: Params, config: SimConfig, *, batched: bool = True) -> Linearisation:
    """Trim and linearise each flight (the kernel behind :func:`~.columns.analyse`; always
    batched arrays, one flight with ``batched=False``)."""
    out, lay, period = _evaluate(params, config, batched, "blocks")
    return Linearisation(
        tuple(np.asarray(b) for b in out["blocks"]),
        np.asarray(out["x"]),
        np.asarray(out["residual"], float),
        np.asarray(out["coupling"], float),
        lay,
        period,
        config.dt,
    )
