"""The JAX flights' sensor noise in the layout of the NumPy reference (``tests/reference_numpy.py``),
so that both loops can be fed the same standard normals."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax.flight.noise import block_noise


@functools.cache
def _noise_fn(n_ticks: int):
    """Jitted keys (B,) -> normals (B, n_ticks, 8), one compile per n_ticks and batch size."""
    return jax.jit(jax.vmap(lambda key: block_noise(key, jnp.arange(n_ticks))))


def noise_for(keys, n_ticks: int) -> np.ndarray:
    """The JAX flights' standard normals, shape (n_ticks, 8, B).

    Row k of flight b is tick k's noise of ``keys[b]`` (:func:`mfsmc_jax.flight.noise.block_noise`):
    gyro phi, theta, psi; accelerometer x, y, z; magnetometer; ultrasonic. ``keys``: typed keys
    of shape (B,) or raw uint32 keys of shape (B, 2); a single key gives B = 1. The dtype is
    JAX's default float (float32, or float64 under ``jax.enable_x64``).
    """
    keys = jnp.asarray(keys)
    typed = jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)
    if keys.ndim == (0 if typed else 1):
        keys = keys[None]
    out = np.asarray(_noise_fn(int(n_ticks))(keys))  # (B, n_ticks, 8)
    return np.ascontiguousarray(np.transpose(out, (1, 2, 0)))
