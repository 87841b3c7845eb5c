"""Sensor noise: standard normals per flight and control tick from a counter-based generator.

The normals of tick k of a flight are a pure function of the flight's key and k, so a flight's
noise depends on neither the batch it runs in nor the block of ticks it is drawn with.

Generator: the Threefry-2x32 block cipher with 20 rounds (Salmon, Moraes, Dror and Shaw, "Parallel
random numbers: as easy as 1, 2, 3", SC 2011; the hash behind ``jax.random``'s default keys),
keyed by the flight's two key words. Tick k, block j (j = 0 .. N_NOISE/2 - 1) encrypts the
counter ``(k, j)``; each block gives two 32-bit words, so a tick costs N_NOISE/2 = 4 hashes. A
word ``b`` becomes a uniform ``u`` on ``(-1, 1)`` from its top 23 bits (``u = 2 m - 1`` for the
mantissa fraction ``m in [0, 1)``, clamped above -1) and a normal ``sqrt 2 erfinv(u)``, the
transform of ``jax.random.normal``.

Against ``jax.random.normal(fold_in(key, k), (8,))`` per tick, 9 hashes (one for the fold-in,
one per normal, whose two words are XORed into one), a tick costs 4; and the noise of a block of
ticks is drawn as one array before the block runs (:func:`block_noise`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

N_NOISE = 8  # standard normals per tick: gyro (3), accelerometer (3), magnetometer, ultrasonic

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)


def _rotate_left_any(x, group, j: int):
    """``x`` rotated left by round j's distance in ``group`` (even groups: the first set)."""
    d = jnp.where(group % 2 == 0, np.uint32(_ROTATIONS[0][j]), np.uint32(_ROTATIONS[1][j]))
    return (x << d) | (x >> (np.uint32(32) - d))


def threefry2x32(k1, k2, x1, x2):
    """Threefry-2x32-20 of the counter ``(x1, x2)`` under the key ``(k1, k2)`` (uint32 arrays,
    broadcast together); returns the two cipher words, the bits of ``jax.random``'s threefry.

    Five groups of four rounds ``x1 += x2; x2 = x1 ^ rotl(x2, r)`` (r: 13, 15, 26, 6 in even
    groups, 17, 29, 16, 24 in odd ones). The key schedule ``ks = (k1, k2, k1 ^ k2 ^ 0x1BD11BDA)``
    is added to the counter before the first group and after group i (i = 0 .. 4), there rotated
    by i + 1 places and with ``i + 1`` added to the second word. The groups run as a
    loop (``lax.fori_loop``), as in ``jax.random`` on CPU: unrolled, XLA fuses the whole chain
    into the kernel that lays the block of ticks out for the tick loop (docs/performance.md).
    """
    x1, x2 = jnp.broadcast_arrays(x1, x2)
    k1, k2 = jnp.broadcast_arrays(k1, k2)  # not to the counters' shape: the loop carries the key
    ks = (k1, k2, k1 ^ k2 ^ _PARITY)

    def group(i, state):
        x1, x2, ks = state
        for j in range(4):
            x1 = x1 + x2
            x2 = x1 ^ _rotate_left_any(x2, i, j)
        x1 = x1 + ks[1]
        x2 = x2 + ks[2] + (i + 1).astype(jnp.uint32)
        return x1, x2, (ks[1], ks[2], ks[0])

    x1, x2, _ = lax.fori_loop(0, 5, group, (x1 + ks[0], x2 + ks[1], ks))
    return x1, x2


def key_words(key):
    """The two uint32 words of a Threefry key: a typed key (``jax.random.key``) or a raw
    ``uint32[2]`` (``jax.random.PRNGKey``)."""
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    if key.shape != (2,) or key.dtype != jnp.uint32:
        raise ValueError(
            f"sensor noise needs a threefry2x32 key (uint32[2]), got {key.dtype}{list(key.shape)}"
        )
    return key[0], key[1]


def normal_from_bits(bits):
    """Standard normals from uint32 words, the transform of ``jax.random.normal`` (module
    docstring): 23 random mantissa bits, a uniform on ``(-1, 1)``, ``sqrt 2 erfinv``.

    In JAX's default float: float32, float64 under ``jax.enable_x64`` (there XLA would otherwise
    keep a float32 ``erfinv`` in float64 where it meets float64 code, and in other places not).
    """
    dtype = jnp.result_type(float)
    mantissa = (bits >> np.uint32(9)) | np.uint32(0x3F800000)
    frac = (lax.bitcast_convert_type(mantissa, jnp.float32) - np.float32(1.0)).astype(dtype)  # [0, 1)
    lo = np.nextafter(np.float32(-1.0), np.float32(0.0)).astype(dtype)
    u = lax.max(jnp.asarray(lo, dtype), frac * (1.0 - lo) + lo)
    return np.sqrt(2.0).astype(dtype) * lax.erf_inv(u)


def block_noise(key, ks):
    """The standard normals of ticks ``ks`` (int array, shape (K,)) of the flight of ``key``:
    shape (K, N_NOISE), row i for tick ``ks[i]``, columns in the sensors' order (gyro phi, theta,
    psi; accelerometer x, y, z; magnetometer; ultrasonic)."""
    k1, k2 = key_words(key)
    counter = jnp.asarray(ks).astype(jnp.uint32)[:, None]
    block = jnp.arange(N_NOISE // 2, dtype=jnp.uint32)[None, :]
    w1, w2 = threefry2x32(k1, k2, counter, block)
    return normal_from_bits(jnp.concatenate([w1, w2], axis=1))


def tick_noise(key, k):
    """The N_NOISE standard normals of one tick ``k`` (:func:`block_noise` of one tick)."""
    return block_noise(key, jnp.asarray(k)[None])[0]
