"""The flight core: one closed-loop flight of one vehicle, pure JAX on scalar leaves.

``trajectory`` (the desired z, phi, theta, psi) -> ``sensors`` (held, noisy samples of the
``plant``) -> ``estimator`` -> a control law (:mod:`mfsmc_jax.controllers`) -> ``plant`` (rigid
body, rotor lag, input delay, RK4), with ``metrics`` accumulated in the scan carry;
``closed_loop`` wires one 400 Hz tick and scans it. Batching happens only at the edge
(:mod:`mfsmc_jax.engine`).
"""
