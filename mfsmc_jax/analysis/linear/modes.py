"""The modes of a channel block: the loop part and the rest, their eigenvalues, and the
dominant one's growth rate [1/s] and frequency [Hz].

The LOOP part of a channel block (N_c, N_c) is the set of coordinates that can reach the
channel's controlled degree of freedom (:data:`.state.TARGETS`) over some number of periods; the
block is exactly block-triangular in the REST, whose eigenvalues cannot appear in the tracking
errors. FROZEN coordinates (identity row and column: constant, influencing nothing) are left out
of both.

A monodromy eigenvalue ``mu`` over ``P`` ticks of ``T`` grows at ``log|mu| / (P T)`` [1/s] and
turns at ``|arg mu| / (2 pi P T)`` [Hz] (``docs/model.md`` §7).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mfsmc_jax.analysis.linear.state import CHANNELS, TARGETS, Layout


def _loop_mask(J: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Coordinates that reach a target over some number of periods (edge j -> i: J[i, j] != 0)."""
    adj = J != 0.0
    live = targets.copy()
    while True:
        new = live | adj[live].any(axis=0)
        if (new == live).all():
            return live
        live = new


def _frozen_mask(J: np.ndarray) -> np.ndarray:
    """Coordinates whose row and column are those of the identity: constant, influence nothing."""
    eye = np.eye(J.shape[0], dtype=bool)
    return ((J != 0.0) == eye).all(axis=0) & ((J != 0.0) == eye).all(axis=1) & (np.diag(J) == 1.0)


def _eigvals_peeled(B: np.ndarray) -> np.ndarray:
    """Eigenvalues of B, first peeling off (exactly, like LAPACK's balancing permutation)
    every coordinate whose column or row has no off-diagonal entry left: its eigenvalue is its
    diagonal entry. This takes the unread shift-register chains out of the eigen-problem, so
    their eigenvalues are exact zeros instead of round-off scatter, and the problem is small."""
    n = B.shape[0]
    if n == 0:
        return np.zeros(0, complex)
    nz = B != 0.0
    np.fill_diagonal(nz, False)
    keep = np.ones(n, bool)
    peeled = []
    while True:
        sub = nz[np.ix_(keep, keep)]
        lone = ~sub.any(axis=0) | ~sub.any(axis=1)
        if not lone.any():
            break
        idx = np.nonzero(keep)[0][lone]
        peeled.append(np.diag(B)[idx])
        keep[idx] = False
        if not keep.any():
            break
    rest = np.linalg.eigvals(B[np.ix_(keep, keep)]) if keep.any() else np.zeros(0, complex)
    return np.concatenate([rest.astype(complex)] + [v.astype(complex) for v in peeled])


def dominant(mu: np.ndarray, pdt: float) -> tuple[float, float, float]:
    if mu.size == 0:
        return -math.inf, 0.0, 0.0
    k = int(np.argmax(np.abs(mu)))
    r = float(abs(mu[k]))
    with np.errstate(divide="ignore"):
        growth = float(np.log(r)) / pdt
    return growth, float(abs(np.angle(mu[k]))) / (2 * math.pi * pdt), r


class ChannelModes(NamedTuple):
    """Eigenvalues of one channel block: of the loop part and of the rest (module docstring)."""

    loop: np.ndarray  # complex eigenvalues of the loop coordinates
    rest: np.ndarray  # of the coordinates that cannot reach the controlled DOF (frozen removed)
    loop_labels: tuple[str, ...]
    rest_labels: tuple[str, ...]
    frozen_labels: tuple[str, ...]


def channel_modes(block: np.ndarray, lay: Layout, c: int) -> ChannelModes:
    """Split one channel block of the monodromy into loop and rest and take the eigenvalues."""
    labels = lay.labels[lay.slices[c]]
    targets = np.array([lab in TARGETS[CHANNELS[c]] for lab in labels])
    if not np.all(np.isfinite(block)):
        raise FloatingPointError(f"channel {CHANNELS[c]}: non-finite Jacobian entries")
    live = _loop_mask(block, targets)
    frozen = _frozen_mask(block) & ~live
    rest = ~live & ~frozen
    mu_l = _eigvals_peeled(block[np.ix_(live, live)])
    mu_r = _eigvals_peeled(block[np.ix_(rest, rest)])
    pick = lambda m: tuple(lab for lab, b in zip(labels, m) if b)
    return ChannelModes(mu_l, mu_r, pick(live), pick(rest), pick(frozen))


def growth_of(mu: np.ndarray, period: int, dt: float) -> tuple[float, float]:
    """(growth [1/s], frequency [Hz]) of the dominant eigenvalue in ``mu``."""
    g, f, _ = dominant(np.asarray(mu), period * dt)
    return g, f
