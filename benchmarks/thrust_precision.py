"""How much roll-moment noise does float32 rotor-thrust storage add? (issue 11's "store deviations
from trim" item, measured before building it)

    python benchmarks/thrust_precision.py [--seed 0]

The default PID flight (``default_params()``, ``SimConfig()``, seed 0) gives the rotor commands of
every tick (saturated, from the traced U1..U4). They are replayed through the rotors' exact
first-order lag, ``T <- c + (T - c) e^{-T/tau}`` per control period (plant.rotor_response over a
whole period), three ways: float64 (the reference), float32 storing the thrust itself (the
simulator: T ~ m g / 4 = 1.05 N, so every update rounds to ~6e-8 N), and float32 storing the
deviation from the hover trim (T - m g / 4, ~1e-3 N). Printed: the RMS and largest roll-moment
error ``U2 = (arm / sqrt 2)(T1 - T2 - T3 + T4)`` against float64 for each, next to the moment
noise the sensors already put into the loop (standard deviation of U2's tick-to-tick change on
the same flight).

Measured (seed 0): float32 absolute thrust 6.1e-8 N m RMS (max 1.9e-7); deviation from trim
3.2e-9 N m (max 1.5e-8); the controller's own U2 changes by 1.1e-5 N m per tick (std), 170 times
the rounding that the deviation form would remove, and U2 itself varies by 3.9e-4 N m. So the
fix would remove a moment noise two orders of magnitude below the sensor-driven one: it is not
built (it would change the plant state's meaning for the trace, the sensors and the linear
analysis for no visible effect).
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def replay(cmds: np.ndarray, decay: float, trim: float, dtype, deviation: bool) -> np.ndarray:
    """Rotor thrusts [N] after each period (float64 out), stored as ``dtype``."""
    offset = trim if deviation else 0.0
    x = np.full(4, trim - offset).astype(dtype)
    c = (cmds - offset).astype(dtype)
    e = dtype(decay)
    out = np.empty(cmds.shape, np.float64)
    for k in range(len(cmds)):
        x = (c[k] + (x - c[k]) * e).astype(dtype)
        out[k] = x.astype(np.float64) + offset
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import jax

    import mfsmc_jax as mj
    from mfsmc_jax.flight import plant

    p, cfg = mj.default_params(), mj.SimConfig()
    res = mj.simulate_jit(p, jax.random.key(args.seed), cfg, 1)
    assert res.trace is not None
    cols = {k: np.asarray(v, np.float64) for k, v in mj.trace_columns(res.trace).items()}
    U = plant.Inputs(*(cols[f"U{i}"] for i in range(1, 5)))
    raw = plant.unmix(U, p.plant)  # NumPy in, NumPy out: the mixing is plain arithmetic
    cmds = np.clip(np.stack([np.asarray(r, np.float64) for r in raw], 1), 0.0, p.plant.t_max)
    decay = math.exp(-cfg.dt / p.actuator.tau)
    trim = p.plant.mass * p.plant.g / 4
    a = p.plant.arm / math.sqrt(2.0)

    def u2(T):
        return a * (T[:, 0] - T[:, 1] - T[:, 2] + T[:, 3])

    ref = u2(replay(cmds, decay, trim, np.float64, False))
    for label, dev in (("float32, thrust stored", False), ("float32, deviation from trim stored", True)):
        d = u2(replay(cmds, decay, trim, np.float32, dev)) - ref
        print(
            f"{label:36}: roll-moment error RMS {np.sqrt(np.mean(d**2)):.3g} N m, max {np.max(np.abs(d)):.3g}"
        )
    step = np.std(np.diff(cols["U2"]))
    print(
        f"{'the sensors, through the PID':36}: U2 tick-to-tick change std {step:.3g} N m; U2 std {np.std(cols['U2']):.3g}"
    )


if __name__ == "__main__":
    main()
