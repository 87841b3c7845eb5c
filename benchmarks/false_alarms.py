"""False alarms of the growth-aware classes on nominal flights, over many noise seeds.

    python benchmarks/false_alarms.py [--seeds 64] [--hover-seeds 32] [--out out/false_alarms]

Flies (1) the default scenario (10 s, manoeuvres, the paper's conditions: 3 ms delay, datasheet
noise, 0.01 rad/s gyro bias) and (2) a 30 s hover at the same conditions, for pid, mfsmc_input,
mfsmc_state and smc, and counts the flights that the growth or drift rule of
:mod:`mfsmc_jax.analysis.stability` classes unstable. The rule of this check was fixed before its data
were seen: every such flight is a false alarm (these loops are stable: the independent
python-control model puts their delay margins at 0.19-0.25 s). Prints the counts by law, status
and cause, and the largest growth rates and tail spreads seen.

Recorded on the development machine (2 cores): 0 false alarms in 256 default-scenario flights
and 128 hover flights. The first version of the rule (every window of the last half, no
minimum count) failed this check: 64/64 PID flights of the default scenario were "growing" (z,
then phi): the descent at 6.5-8.5 s and the 0.09 Hz ringing fitted over 4 s. Hence quiet windows
only and at least 8 of them (see mfsmc_jax/flight/metrics.py).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

LAWS = ["pid", "mfsmc_input", "mfsmc_state", "smc"]
HOVER = """
[scenario.trajectory.z]
base = 1.0
steps = []
[scenario.trajectory.phi]
steps = []
[scenario.trajectory.theta]
sines = []
[scenario.trajectory.psi]
ramps = []
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--hover-seeds", type=int, default=32)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    from mfsmc_jax.engine.parallel import use_cpu_devices

    use_cpu_devices()
    import tomllib

    import jax
    import pandas as pd

    from mfsmc_jax.engine.sweep import run_sweep, sweep_from_table

    out = Path(args.out or tempfile.mkdtemp(prefix="false_alarms_"))
    laws = ", ".join(f'"{law}"' for law in LAWS)
    cases = {
        "default": f"[scenario]\nduration = 10.0\n[sweep]\ncontrollers = [{laws}]\nseeds = {args.seeds}\n",
        "hover": f"[scenario]\nduration = 30.0\n{HOVER}\n[sweep]\ncontrollers = [{laws}]\n"
        f"seeds = {args.hover_seeds}\nseed = 1\n",
    }
    n_dev = len(jax.local_devices())
    for name, text in cases.items():
        sweep = sweep_from_table(tomllib.loads(text))
        table = run_sweep(sweep, out / name, n_devices=n_dev, progress=False)
        alarms = table["cause"].str.startswith(("growing", "drifting"))
        print(f"{name}: {len(table)} flights, {int(alarms.sum())} classed unstable by growth or drift")
        print(table.groupby(["controller", "status", "cause"]).size().to_string())
        cols = [c for c in table if c.startswith(("growth_", "tail_std_"))]
        print(table.groupby("controller")[cols].max().round(4).to_string())
        pd.set_option("display.width", 160)


if __name__ == "__main__":
    main()
