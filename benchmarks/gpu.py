"""GPU benchmark, prepared to run as one short script on a machine with a CUDA GPU.

    pip install -e '.[cuda]'
    python benchmarks/gpu.py [--controllers pid mfsmc_state] [--duration 2] [--max-log2 20]
                             [--out DIR]

For each law and each batch of 2^14, 2^15, ... 2^max-log2 flights (stopping at the first batch
that does not fit in device memory), it prints and records:

* compile time [s] (``run_batch``'s ahead-of-time compile, timed apart) and the wall time of one
  run after it;
* closed-loop ticks per second (flights x ticks / run time);
* the device's peak memory in use [GiB] (``Device.memory_stats()``, where the backend has it).

Then the table check the CPU tests make, on this device: a small sweep run with two chunk sizes
must give the same table bit for bit; and its difference to the same sweep on the CPU (a fresh
process with ``JAX_PLATFORMS=cpu``), reported as the largest relative difference per metric
family (XLA's GPU and CPU kernels round differently: equal tables across backends are not
promised, classes should agree). Everything goes to ``DIR/gpu_benchmark.json`` too.

No GPU figures are in the README until this has run on one: the project runs and tests on CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SMALL_SWEEP = """
[scenario]
duration = 2.0
[sweep]
controllers = ["pid", "mfsmc_state"]
seeds = 8
seed = 3
[sweep.grid]
"delay.input" = [0.0, 0.005, 0.01]
"sensors.noise_scale" = [0.5, 1.0, 2.0]
"""


def throughput(laws: list[str], duration: float, max_log2: int) -> list[dict]:
    import jax
    import numpy as np

    import mfsmc_jax as mj
    from mfsmc_jax.engine.parallel import compile_seconds, run_batch

    device = jax.devices()[0]
    rows = []
    for law in laws:
        cfg = mj.SimConfig(controller=law, duration=duration)
        base = mj.default_params()
        for k in range(14, max_log2 + 1):
            b = 2**k
            params = jax.tree.map(lambda x: np.full((b,), x, np.float32), base)
            ids = np.arange(b)
            try:
                t0 = time.perf_counter()
                run_batch(params, ids, 0, cfg, 1)
                first = time.perf_counter() - t0
                t0 = time.perf_counter()
                run_batch(params, ids, 0, cfg, 1)
                run = time.perf_counter() - t0
            except Exception as e:  # out of memory: the largest batch is the previous one
                print(f"{law} batch 2^{k}: {type(e).__name__}: {str(e)[:200]}")
                break
            stats = device.memory_stats() or {}
            peak = stats.get("peak_bytes_in_use")
            row = {
                "law": law,
                "batch": b,
                "compile_s": round(compile_seconds(cfg, 1, b) or first - run, 2),
                "run_s": round(run, 3),
                "ticks_per_s": round(b * cfg.n_ticks / run),
                "peak_GiB": round(peak / 2**30, 2) if peak else None,
            }
            rows.append(row)
            print(
                f"{law:12s} 2^{k:<2d} compile {row['compile_s']:7.2f} s  run {run:7.3f} s  "
                f"{row['ticks_per_s']:>14,} ticks/s  peak {row['peak_GiB']} GiB",
                flush=True,
            )
    return rows


def small_sweep(folder: Path, chunk_size: int, env: dict | None = None) -> Path:
    """The small sweep, run by the CLI in a fresh process (optionally on another backend)."""
    cfg = folder / "small.toml"
    cfg.write_text(SMALL_SWEEP)
    out = folder / f"c{chunk_size}{'-cpu' if env else ''}"
    cmd = [sys.executable, "-m", "mfsmc_jax.cli", "sweep", str(cfg), "--out", str(out), "--quiet"]
    cmd += ["--chunk-size", str(chunk_size)]
    r = subprocess.run(cmd, env={**os.environ, **(env or {})}, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"the small sweep failed:\n{r.stderr[-3000:]}")
    return out / "results.parquet"


def table_check(folder: Path) -> dict:
    import numpy as np
    import pandas as pd

    a = pd.read_parquet(small_sweep(folder, 64))
    b = pd.read_parquet(small_sweep(folder, 100))
    same = a.equals(b)
    cpu = pd.read_parquet(small_sweep(folder, 64, {"JAX_PLATFORMS": "cpu"}))
    worst = {}
    for col in a.columns:
        if a[col].dtype.kind == "f" and col.startswith(("rms_", "max_", "final_", "osc_", "effort_")):
            x, y = a[col].to_numpy(), cpu[col].to_numpy()
            ok = np.isfinite(x) & np.isfinite(y)
            rel = np.abs(x[ok] - y[ok]) / np.maximum(np.abs(y[ok]), 1e-12)
            family = col.split("_")[0]
            worst[family] = max(worst.get(family, 0.0), float(rel.max()) if rel.size else 0.0)
    classes = float((a["status"] == cpu["status"]).mean())
    print(f"same table for chunk sizes 64 and 100 on this device: {same}")
    print(
        f"GPU vs CPU: status agrees for {100 * classes:.1f}% of {len(a)} flights; largest relative "
        f"difference per metric family: {worst}"
    )
    return {
        "same_table_across_chunk_sizes": bool(same),
        "status_agreement_vs_cpu": classes,
        "max_rel_diff_vs_cpu": worst,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controllers", nargs="+", default=["pid", "mfsmc_state"])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--max-log2", type=int, default=20)
    ap.add_argument("--out", default=os.environ.get("OUT", "out/gpu"))
    args = ap.parse_args()
    import jax

    device = jax.devices()[0]
    print(f"JAX {jax.__version__}, backend {jax.default_backend()}, device {device.device_kind}")
    if jax.default_backend() == "cpu":
        print("note: no GPU here; the figures below are the CPU's")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "device": device.device_kind,
        "throughput": throughput(args.controllers, args.duration, args.max_log2),
    }
    with tempfile.TemporaryDirectory() as tmp:
        record["table_check"] = table_check(Path(tmp))
    (out / "gpu_benchmark.json").write_text(json.dumps(record, indent=1))
    print(f"wrote {out / 'gpu_benchmark.json'}")


if __name__ == "__main__":
    main()
