"""The stated result for the paper's laws (docs/reliability.md, "The paper's laws under one
distribution"): benchmarks/paper_laws.py's stored record is of the shipped config, and holds the
claims the text makes of it. No flights.

The checks were written after the runs, from the text's claims (not fixed before the data)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from mfsmc_jax.config.estimate import load_estimate

ROOT = Path(__file__).resolve().parents[1]
RECORD = json.loads((ROOT / "benchmarks" / "paper_laws.json").read_text())
LAWS = RECORD["laws"]


def st(design: dict, metric: str) -> dict[str, float]:
    return {r["parameter"]: r["ST"] for r in design["indices"] if r["metric"] == metric}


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
def test_importance_sampling_agrees_with_crude_and_the_mass_drives_the_failures(law):
    imp, crude = LAWS[law]["importance"], LAWS[law]["crude"]
    assert crude["flights"] == 20000 and crude["seed"] != imp["seed"]
    assert imp["ci_low"] <= crude["p"] <= imp["ci_high"]  # each importance interval holds crude's p
    assert 0.02 < crude["p"] < 0.06 and crude["details"]["diverged"] > 0.8 * crude["details"]["failures"]
    by_mass = crude["details"]["by_mass"]
    assert by_mass[0]["failed"] / by_mass[0]["flights"] > 10 * by_mass[-1]["failed"] / by_mass[-1]["flights"]
    for design in LAWS[law]["sensitivity"]:  # both seeds: mass first, rotor lag last
        s = st(design, "unstable")
        order = sorted(s, key=s.get, reverse=True)
        assert order[0] == "plant.mass_scale" and order[-1] == "actuator.tau", s


def test_the_pid_never_fails_and_the_mass_alone_sets_its_altitude_error():
    pid = LAWS["pid"]
    assert pid["crude"]["p"] == 0.0 and pid["crude"]["ci_high"] < 2e-4 and pid["crude"]["flights"] == 20000
    imp = pid["importance"]
    assert imp["p"] == 0.0 and imp["flights"] == 20000 and imp["max_score"] < 1.0
    (design,) = pid["sensitivity"]
    assert design["ab_unstable"] == 0 and all(math.isnan(v) for v in st(design, "unstable").values())
    rms = st(design, "rms_z")
    assert rms.pop("plant.mass_scale") >= 0.95 and max(rms.values()) < 0.01
