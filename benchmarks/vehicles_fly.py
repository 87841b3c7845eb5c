"""Each shipped vehicle flies (issue 35 item 3): the PID design margins per vehicle and 16 noise
seeds of every law on the hover and the default trajectory, stored in ``vehicles_fly.json``
(``tests/test_vehicles.py`` reads it; ``docs/vehicles.md`` shows it).

Pass rule, fixed before the flights were looked at: a (vehicle, law, flight) passes when none of
its 16 seeds diverges (``metrics.*``: the vehicle's own limits) and every seed's largest true
altitude error stays under half the vehicle's ``metrics.z_error_limit`` and its largest roll and
pitch errors under 0.3 rad. The design passes when every channel meets the vehicle's targets
(phase margin, both gain margins, slowest pole, stable) on ``controllers.pid_design``'s model, and
the gains the design gives now are the ones the vehicle file stores.

Flights of one law and one sensor set share one compile: the vehicles are parameters (the
crazyflie2's gyro yaw and the hummingbird's barometer are static options, so each of those is a
compile of its own).

    nice -n 10 .venv/bin/python benchmarks/vehicles_fly.py      # about 15 min on 2 busy cores
    nice -n 10 .venv/bin/python benchmarks/vehicles_fly.py --diagnose   # adds the failures' variants

``--diagnose`` flies the variants behind docs/vehicles.md §6 (one change from a vehicle file per
row, on the law and flight that fails there; the seeds of ``jax.random.key(1)``) and adds them to
the stored JSON under ``diagnosis``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax.flight.closed_loop import simulate_batch
from mfsmc_jax.params import hover_trajectory, replace_path
from mfsmc_jax.vehicles import design, load_vehicle, pid_targets, vehicle_names, vehicle_scenario

ROOT = Path(__file__).resolve().parent
OUT = ROOT / "vehicles_fly.json"
LQR = str(ROOT.parent / "examples" / "plugins" / "lqr.py")
LAWS = ("pid", "mfsmc_input", "mfsmc_state", "lqr")
SEEDS = 16
MASTER_SEED = 35
FLIGHTS = ("hover", "default")
TILT_BOUND = 0.3  # rad: the pass rule's bound on max |phi - phi_ref|, |theta - theta_ref|
METRICS = ("rms_z", "rms_phi", "rms_theta", "rms_psi", "max_z", "max_phi", "max_theta", "max_psi", "sat_frac")


def design_rows() -> dict:
    out = {}
    for name in vehicle_names():
        params, _ = vehicle_scenario(name)
        if name == "ardrone2":
            from mfsmc_jax.controllers.pid_design import design_margins

            margins, regenerated, targets = design_margins(params), None, {}
        else:
            d = design(name)
            margins, regenerated, targets = d.margins, d.pid, pid_targets(load_vehicle(name))
        full = {"phase_margin": 45.0, "gain_margin_db": 6.0, "max_time_constant": 5.0} | targets
        meets = all(
            m.stable
            and m.phase_margin >= full["phase_margin"] - 1e-9
            and min(m.gain_margin_db, m.gain_margin_low_db) >= full["gain_margin_db"] - 1e-9
            and m.slowest_time_constant <= full["max_time_constant"] + 1e-9
            for m in margins.values()
        )
        stored = regenerated is None or regenerated == params.pid
        out[name] = {
            "targets": full,
            "margins": {ch: m._asdict() for ch, m in margins.items()},
            "meets_targets": bool(meets),
            "stored_gains_regenerate": bool(stored),
            "pid": {ch: getattr(params.pid, ch)._asdict() for ch in ("z", "phi", "theta", "psi")},
        }
    return out


def fly(law: str, flight: str) -> dict:
    """16 seeds of every vehicle, grouped by sensor set (one compile each)."""
    groups: dict = {}
    for name in vehicle_names():
        sets = [f"controller={law}"] + (["plugins=[" + json.dumps(LQR) + "]"] if law == "lqr" else [])
        params, config = vehicle_scenario(name, tuple(sets))
        if flight == "hover":
            params = params._replace(trajectory=hover_trajectory(1.0))
        groups.setdefault(config, []).append((name, params))
    out = {}
    keys = jax.random.split(jax.random.key(MASTER_SEED), SEEDS)
    for config, members in groups.items():
        flights = [p for _, p in members for _ in range(SEEDS)]
        batch = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]), *flights)
        t0 = time.perf_counter()
        m = simulate_batch(batch, jnp.concatenate([keys] * len(members)), config)
        m = jax.tree.map(np.asarray, jax.block_until_ready(m))
        seconds = time.perf_counter() - t0
        for i, (name, params) in enumerate(members):
            sl = slice(i * SEEDS, (i + 1) * SEEDS)
            diverged = np.asarray(m.diverged[sl], bool)
            row = {k: [float(v) for v in getattr(m, k)[sl]] for k in METRICS}
            zlim = float(params.metrics.z_error_limit)
            ok = (
                not diverged.any()
                and max(row["max_z"]) < 0.5 * zlim
                and max(max(row["max_phi"]), max(row["max_theta"])) < TILT_BOUND
            )
            out[name] = {
                "diverged": int(diverged.sum()),
                "passes": bool(ok),
                "z_error_limit": zlim,
                "sensors": [config.yaw_sensor, config.altitude_sensor],
                "seconds_group": seconds,
                **row,
            }
        print(f"{law:12s} {flight:8s} {[n for n, _ in members]} {seconds:.1f} s", file=sys.stderr)
    return out


# (vehicle, law, flight, seeds) -> {label: {dotted path: value}}: docs/vehicles.md §6.
DIAGNOSIS = {
    ("hummingbird", "mfsmc_state", "hover", 8): {
        "as shipped (L 250)": {},
        "noise off": {"sensors.noise_scale": 0.0},
        "noise and bias off": {"sensors.noise_scale": 0.0, "sensors.gyro_bias_scale": 0.0},
        "baro sigma 4 mm": {"sensors.sonar_sigma": 0.004},
        "model.tau 0.3": {"model.tau": 0.3},
        "rotors 0.25/0.3, L 5": {"actuator.tau": 0.25, "model.tau": 0.3, "estimator.smd_L": 5.0},
        "rotors 0.25/0.3, L 5, 4 mm": {
            "actuator.tau": 0.25,
            "model.tau": 0.3,
            "estimator.smd_L": 5.0,
            "sensors.sonar_sigma": 0.004,
        },
        "alt_tau 0.02": {"estimator.alt_tau": 0.02},
    },
    ("crazyflie2", "mfsmc_input", "default", 16): {
        "as shipped (L 17.4)": {},
        "noise off": {"sensors.noise_scale": 0.0},
        "L 40": {"estimator.smd_L": 40.0},
        "range sigma x0.25": {"sensors.sonar_sigma": 0.000625},
        "rotors 0.25/0.3, L 5": {"actuator.tau": 0.25, "model.tau": 0.3, "estimator.smd_L": 5.0},
        "model.tau 0.3": {"model.tau": 0.3},
    },
}


def diagnose() -> dict:
    out = {}
    for (name, law, flight, n), variants in DIAGNOSIS.items():
        params, config = vehicle_scenario(name, (f"controller={law}",))
        if flight == "hover":
            params = params._replace(trajectory=hover_trajectory(1.0))
        flights = []
        for changes in variants.values():
            p = params
            for path, value in changes.items():
                p = replace_path(p, path, value)
            flights += [p] * n
        batch = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]), *flights)
        keys = jnp.concatenate([jax.random.split(jax.random.key(1), n)] * len(variants))
        m = jax.tree.map(np.asarray, jax.block_until_ready(simulate_batch(batch, keys, config)))
        rows = {}
        for i, label in enumerate(variants):
            sl = slice(i * n, (i + 1) * n)
            t_fail = float(np.min(m.t_fail[sl]))
            rows[label] = {
                "changes": variants[label],
                "diverged": int(m.diverged[sl].sum()),
                "seeds": n,
                "max_z": float(m.max_z[sl].max()),
                "max_phi": float(m.max_phi[sl].max()),
                "sat_frac": float(m.sat_frac[sl].mean()),
                "first_fall": t_fail if np.isfinite(t_fail) else None,
            }
            print(f"{name} {law} {flight} {label:28s} {rows[label]}")
        out[f"{name} {law} {flight}"] = rows
    return out


def main() -> None:
    if sys.argv[1:] == ["--diagnose"]:
        stored = json.loads(OUT.read_text())
        stored["diagnosis"] = diagnose()
        OUT.write_text(json.dumps(stored, indent=1) + "\n")
        return
    result: dict = {"seeds": SEEDS, "master_seed": MASTER_SEED, "laws": list(LAWS), "flights": list(FLIGHTS)}
    result["design"] = design_rows()
    print(
        json.dumps(
            {k: (v["meets_targets"], v["stored_gains_regenerate"]) for k, v in result["design"].items()}
        )
    )
    only = sys.argv[1:] or list(LAWS)
    runs = {}
    for law in only:
        for flight in FLIGHTS:
            runs.setdefault(law, {})[flight] = fly(law, flight)
    result["runs"] = runs
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    for law, by_flight in runs.items():
        for flight, rows in by_flight.items():
            for name, r in rows.items():
                print(
                    f"{name:12s} {law:12s} {flight:8s} diverged {r['diverged']:2d}/{SEEDS} "
                    f"max_z {max(r['max_z']):.3f} m  max_phi {max(r['max_phi']):.3f}  max_theta "
                    f"{max(r['max_theta']):.3f}  rms_z {np.mean(r['rms_z']):.4f}  sat {np.mean(r['sat_frac']):.3f} "
                    f"{'ok' if r['passes'] else 'FAIL'}"
                )


if __name__ == "__main__":
    main()
