"""The stated result for the paper's laws (docs/reliability.md, "The paper's laws under one
distribution"): benchmarks/paper_laws.py's stored record is of the shipped config, and holds the
claims the text makes of it. No flights.

The checks were written after the runs, from the text's claims (not fixed before the data). A
ranking of the Sobol' indices is claimed only where the 95% intervals separate it (one input's
lower end above the other's upper end); where they overlap the text says the order is not
resolved, and so does the test."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from mfsmc_jax import runtime
from mfsmc_jax.config.estimate import load_estimate

ROOT = Path(__file__).resolve().parents[1]
RECORD = json.loads((ROOT / "benchmarks" / "paper_laws.json").read_text())
LAWS = RECORD["laws"]


DIGEST_MODULES = (
    "mfsmc_jax.engine.estimate",
    "mfsmc_jax.engine.sensitivity",
    "mfsmc_jax.config.estimate",
    "mfsmc_jax.config.sensitivity",
)
DIGEST_FILES = ("benchmarks/paper_laws.py",)


def st(design: dict, metric: str) -> dict[str, float]:
    return {r["parameter"]: r["ST"] for r in design["indices"] if r["metric"] == metric}


def above(design: dict, metric: str, a: str, b: str) -> bool:
    """``a``'s total index above ``b``'s, resolved: its 95% interval's lower end above ``b``'s upper end."""
    rows = {r["parameter"]: r for r in design["indices"] if r["metric"] == metric}
    return rows[a]["ST_lo"] > rows[b]["ST_hi"]


def test_the_record_is_of_this_build():
    stamp = RECORD.get("build")
    assert stamp is not None and stamp["digest"] == runtime.build_digest(DIGEST_MODULES, DIGEST_FILES)


def test_the_record_is_of_the_shipped_config():
    job = load_estimate(ROOT / RECORD["config"], "pid")
    assert RECORD["duration"] == job.sweep.raw["scenario"]["duration"] == 10.0
    assert RECORD["event"] == job.event.describe()
    shipped = {
        a.path: {"dist": a.dist, "args": list(a.args), "min": a.lo, "max": a.hi} for a in job.sweep.random
    }
    assert RECORD["distribution"] == shipped
    assert set(LAWS) == {"pid", "mfsmc_state", "mfsmc_input"}


@pytest.mark.parametrize("law", ["mfsmc_state", "mfsmc_input"])
def test_importance_sampling_agrees_with_crude_and_what_the_intervals_rank(law):
    imp, crude = LAWS[law]["importance"], LAWS[law]["crude"]
    assert crude["flights"] == 20000 and crude["seed"] != imp["seed"]
    assert imp["ci_low"] <= crude["p"] <= imp["ci_high"]  # each importance interval holds crude's p
    assert 0.02 < crude["p"] < 0.06 and crude["details"]["diverged"] > 0.8 * crude["details"]["failures"]
    by_mass = crude["details"]["by_mass"]
    assert by_mass[0]["failed"] / by_mass[0]["flights"] > 10 * by_mass[-1]["failed"] / by_mass[-1]["flights"]
    others = ("plant.mass_scale", "sensors.noise_scale", "noise")
    for design in LAWS[law]["sensitivity"]:  # both seeds: the rotor lag last, resolved
        assert all(above(design, "unstable", x, "actuator.tau") for x in others), st(design, "unstable")
        mass_first = all(above(design, "unstable", "plant.mass_scale", x) for x in others[1:])
        # mfsmc_state: the mass first, resolved; mfsmc_input: the mass, the noise level and the
        # realisation overlap (the text: not resolved)
        assert mass_first == (law == "mfsmc_state"), st(design, "unstable")


def test_the_pid_never_fails_and_the_mass_alone_sets_its_altitude_error():
    pid = LAWS["pid"]
    assert pid["crude"]["p"] == 0.0 and pid["crude"]["ci_high"] < 2e-4 and pid["crude"]["flights"] == 20000
    imp = pid["importance"]
    assert imp["p"] == 0.0 and imp["flights"] == 20000 and imp["max_score"] < 1.0
    (design,) = pid["sensitivity"]
    assert design["ab_unstable"] == 0 and all(math.isnan(v) for v in st(design, "unstable").values())
    rms = st(design, "rms_z")
    assert rms.pop("plant.mass_scale") >= 0.95 and max(rms.values()) < 0.01
