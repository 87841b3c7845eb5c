"""The random streams: every role that draws random numbers, and the root key each role draws from.

A role's root is ``fold_in(key(seed), TAG)``: the Threefry-2x32 key ``(0, seed)`` of a master seed
(``jax.random.key``) folded with the role's tag (``jax.random.fold_in``: the Threefry-2x32-20
hash of the counter ``(0, TAG)``, :func:`mfsmc_jax.flight.noise.threefry2x32`; it does not depend
on JAX's ``jax_threefry_partitionable`` flag). Keys within a role fold the root further
(a flight id, an axis' path words); the numbers are drawn from those keys with our own counter
hash (``threefry2x32``), never with ``jax.random``'s samplers, whose values depend on that flag.

==================  ====  =======================================================================
role                tag   key of one draw (``f`` = ``fold_in``)
==================  ====  =======================================================================
sensor noise        1     ``f(root(seed), flight_id)``; tick k, block j: counter ``(k, j)``
random axes         2     ``f(f(f(root(seed), w0), w1), flight_id)``, ``(w0, w1)``: the axis'
                          :func:`path_words`; counter ``(0, 0)``
held-out noise      3     as the sensor noise, for tune's held-out flights (``tune.holdout_seed``)
held-out axes       4     as the random axes, for tune's held-out flights
falsify random      5     falsify's random baseline: ``root(seed)`` with counter
                          ``(candidate, coordinate)``, candidates counted over all generations
probability         6     the failure-probability estimator's samplers (``mfsmc-jax estimate``):
                          ``root(seed)`` with counter ``(block, element)``, blocks counted over
                          the run (:class:`mfsmc_jax.analysis.rare.Draws`)
estimate noise      7     as the sensor noise, for ``estimate``'s flights (one fresh flight id,
                          so one fresh noise key, per flight flown)
sensitivity noise   8     ``mfsmc-jax sensitivity``: ``f(root(seed), noise_id)``, one id per row
                          of the design's matrices A and B (:mod:`mfsmc_jax.engine.sensitivity`)
sensitivity design  9     ``mfsmc-jax sensitivity``: ``root_data(seed)`` seeds NumPy's generator
                          for the Sobol' sequence's scrambling and the bootstrap
==================  ====  =======================================================================

A sweep's flights (and ``mfsmc-jax simulate --seed N --flight I``: flight I of a sweep with master
seed N) use the sensor-noise and random-axes roles; tune's held-out flights the held-out pair
(:data:`FLIGHT_STREAMS`). Two roles of one seed, or one role of two seeds, never share a key
(``tests/test_streams.py`` checks it over ranges of seeds and ids). CMA-ES (``cma``) draws from
its own generator (NumPy's Mersenne Twister seeded by an integer, :func:`cmaes_seed`), not from a
Threefry key, so it cannot share one with these roles.

Seeds are integers in ``[0, MAX_SEED]``: the 32-bit word that ``key(seed)`` keeps.

No JAX at import (the config layer validates seeds without starting JAX).
"""

from __future__ import annotations

import dataclasses
import hashlib

MAX_SEED = 2**32 - 1
SEED_RANGE = f"an integer in [0, {MAX_SEED}] (0 .. 2**32 - 1)"

NOISE = 1
AXES = 2
HOLDOUT_NOISE = 3
HOLDOUT_AXES = 4
FALSIFY_RANDOM = 5
PROBABILITY = 6
ESTIMATE_NOISE = 7
SENSITIVITY_NOISE = 8
SENSITIVITY_DESIGN = 9

TAGS = {
    "noise": NOISE,
    "axes": AXES,
    "holdout_noise": HOLDOUT_NOISE,
    "holdout_axes": HOLDOUT_AXES,
    "falsify_random": FALSIFY_RANDOM,
    "probability": PROBABILITY,
    "estimate_noise": ESTIMATE_NOISE,
    "sensitivity_noise": SENSITIVITY_NOISE,
    "sensitivity_design": SENSITIVITY_DESIGN,
}
# The (noise, random axes) tags of a set of flights: a sweep's, or tune's held-out flights.
FLIGHT_STREAMS = {"sweep": (NOISE, AXES), "holdout": (HOLDOUT_NOISE, HOLDOUT_AXES)}


MAX_FLIGHT_ID = 2**31 - 1  # flight ids are int32 in a batch
FLIGHT_RANGE = f"an integer in [0, {MAX_FLIGHT_ID}]"


def flight_allowed(value: object) -> bool:
    """True for an ``int`` (not a bool) in ``[0, MAX_FLIGHT_ID]``."""
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_FLIGHT_ID


def seed_allowed(value: object) -> bool:
    """True for an ``int`` (not a bool) in ``[0, MAX_SEED]``."""
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_SEED


def root(seed, tag: int):
    """The root key of role ``tag`` under master ``seed``: ``fold_in(key(seed), tag)`` (a typed
    key; ``seed`` may be traced, a uint32 scalar)."""
    import jax
    import numpy as np

    if isinstance(seed, int):
        if not seed_allowed(seed):
            raise ValueError(f"seed {seed!r}: allowed {SEED_RANGE}")
        seed = np.uint32(seed)
    return jax.random.fold_in(jax.random.key(seed, impl="threefry2x32"), tag)


def root_data(seed: int, tag: int):
    """:func:`root` as its raw key data, a NumPy ``uint32[2]``: ``fold_in((0, seed), tag)``,
    hashed in NumPy (:func:`fold_in_numpy`), so that no JAX call queues behind running kernels."""
    import numpy as np

    if not seed_allowed(int(seed)):
        raise ValueError(f"seed {seed!r}: allowed {SEED_RANGE}")
    return np.array(fold_in_numpy(0, int(seed), tag), dtype=np.uint32)


def flight_key(seed, flight_id, tag: int = NOISE):
    """The noise key of one flight: ``fold_in(root(seed, tag), flight_id)`` (typed key)."""
    import jax

    return jax.random.fold_in(root(seed, tag), flight_id)


def path_words(path: str) -> tuple[int, int]:
    """Two 32-bit words naming a random axis: the first 8 bytes of SHA-256 of its dotted path
    (big-endian). By path, not by position: adding or reordering axes leaves the others' draws."""
    digest = hashlib.sha256(path.encode()).digest()
    return int.from_bytes(digest[:4], "big"), int.from_bytes(digest[4:8], "big")


def axis_root(seed: int, path: str, tag: int = AXES):
    """The key of one random axis (before the flight id): ``f(f(root(seed, tag), w0), w1)``."""
    import jax

    w0, w1 = path_words(path)
    return jax.random.fold_in(jax.random.fold_in(root(seed, tag), w0), w1)


def axis_root_data(seed: int, path: str, tag: int = AXES):
    """:func:`axis_root` as its raw key data, a NumPy ``uint32[2]`` (hashed in NumPy)."""
    import numpy as np

    w0, w1 = path_words(path)
    k = root_data(seed, tag)
    k = fold_in_numpy(k[0], k[1], w0)
    return np.array(fold_in_numpy(k[0], k[1], w1), dtype=np.uint32)


def unit_uniform(w1, w2):
    """Uniforms in ``(0, 1)`` from two 32-bit words each (NumPy, float64): 52 bits ``k`` (all of
    ``w1``, the top 20 of ``w2``) and ``u = (k + 1/2) / 2**52``, exact in float64, never 0 or 1,
    symmetric about 1/2."""
    import numpy as np

    k = (np.asarray(w1, dtype=np.uint64) << np.uint64(20)) | (
        np.asarray(w2, dtype=np.uint64) >> np.uint64(12)
    )
    return (k.astype(np.float64) + 0.5) / 2.0**52


def fold_in_numpy(k1, k2, data):
    """``jax.random.fold_in`` of the Threefry key ``(k1, k2)`` with 32-bit ``data`` (arrays
    broadcast), in NumPy: the hash of the counter ``(0, data)``; returns the new key's words."""
    import numpy as np

    data = np.asarray(data, dtype=np.uint32)
    return threefry2x32_numpy(k1, k2, np.zeros_like(data), data)


def standard_normal(u):
    """Standard normals ``sqrt 2 erfinv(2 u - 1)`` of uniforms ``u`` in ``(0, 1)`` (float64; the
    inverse CDF the sensor noise uses, :func:`mfsmc_jax.flight.noise.normal_from_bits`, there in
    float32 from 23 bits). From :func:`unit_uniform`, ``|z| <= 8.1``."""
    import numpy as np
    from scipy.special import erfinv

    return np.sqrt(2.0) * erfinv(2.0 * np.asarray(u, dtype=np.float64) - 1.0)


_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = 0x1BD11BDA


def threefry2x32_numpy(k1, k2, x1, x2):
    """Threefry-2x32-20 in NumPy (uint32 arrays, broadcast together): the same words as
    :func:`mfsmc_jax.flight.noise.threefry2x32` (``tests/test_streams.py`` checks it), without
    starting JAX, for the samplers that draw on the host."""
    import numpy as np

    with np.errstate(over="ignore"):
        k1, k2, x1, x2 = np.broadcast_arrays(*(np.asarray(v, dtype=np.uint32) for v in (k1, k2, x1, x2)))
        ks = (k1, k2, k1 ^ k2 ^ np.uint32(_PARITY))
        x1, x2 = x1 + ks[0], x2 + ks[1]
        for i in range(5):
            for r in _ROTATIONS[i % 2]:
                x1 = x1 + x2
                x2 = x1 ^ ((x2 << np.uint32(r)) | (x2 >> np.uint32(32 - r)))
            x1 = x1 + ks[(i + 1) % 3]
            x2 = x2 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x1, x2


def cmaes_seed(seed: int) -> int:
    """The integer seed handed to ``cma`` for the optimiser seed ``seed``: ``seed % (2**32 - 2) + 1``
    (``cma`` reads 0 as "seed from the clock"; NumPy takes seeds below 2**32)."""
    return (int(seed) % (2**32 - 2)) + 1


@dataclasses.dataclass(frozen=True)
class Stream:
    """A role under a master seed: what :func:`mfsmc_jax.engine.parallel.run_batch` draws a
    batch's noise from (``Stream(seed, NOISE)`` for a sweep's flights)."""

    seed: int
    tag: int = NOISE

    def root_data(self):
        return root_data(self.seed, self.tag)
