"""Do the paper's conclusions travel (docs/results.md, "Do the paper's conclusions travel to other
vehicles?"): the stored record of ``benchmarks/vehicle_conclusions.py`` is of this build and of the
committed distributions, docs/results.md holds the tables generated from it, and the ardrone2
baseline flies the AR.Drone's claim (f) again. No flights.

The baseline's rule was fixed before its run: the same config, seeds and vehicle (the package
defaults, bit for bit) give the report's ratios of Table f2 (docs/paper_reproduction.md) to the
four significant digits the report prints."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import pytest

from mfsmc_jax import runtime
from mfsmc_jax.config import scenario

ROOT = Path(__file__).resolve().parents[1]
PATH = ROOT / "benchmarks" / "vehicle_conclusions.json"
RECORD: dict[str, Any] = json.loads(PATH.read_text()) if PATH.exists() else {"vehicles": {}}
VEHICLES: dict[str, Any] = RECORD["vehicles"]


def _harness():
    spec = importlib.util.spec_from_file_location(
        "vehicle_conclusions", ROOT / "benchmarks" / "vehicle_conclusions.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


HARNESS = _harness()
PARTS = [(v, p) for v, e in VEHICLES.items() for p in HARNESS.PARTS if p in e]


def test_every_vehicle_and_part_is_stored():
    assert PARTS, "no record: run benchmarks/vehicle_conclusions.py"
    missing = [(v, p) for v in HARNESS.VEHICLES for p in HARNESS.PARTS if p not in VEHICLES.get(v, {})]
    assert not missing, f"not stored: {missing}"


@pytest.mark.parametrize(("vehicle", "part"), PARTS)
def test_the_record_is_of_this_build(vehicle, part):
    digest = runtime.build_digest(HARNESS.DIGEST_MODULES[part], HARNESS.DIGEST_FILES[part])
    assert VEHICLES[vehicle][part]["build"]["digest"] == digest, (
        f"stale: re-run benchmarks/vehicle_conclusions.py --vehicles {vehicle} --parts {part}"
    )


def test_the_docs_hold_the_tables_of_the_record():
    text = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    assert HARNESS.docs_block(text) == HARNESS.tables(RECORD), (
        "docs/results.md differs from the record: python benchmarks/vehicle_conclusions.py --table --write-docs"
    )


def test_the_distributions_are_the_committed_rule():
    """sweeps/vehicles/estimate.toml with the rotor lag's axis is estimate_mass.toml for ardrone2,
    and every vehicle's estimate flew its own lag's axis by the same rule and the default method."""
    from mfsmc_jax.config.estimate import DEFAULTS

    mass = scenario.read_toml(ROOT / "sweeps" / "estimate_mass.toml")["sweep"]["random"]
    mine = scenario.read_toml(ROOT / HARNESS.ESTIMATE_CONFIG)["sweep"]["random"]
    assert {**mine, "actuator.tau": HARNESS.tau_axis(0.25)} == mass
    assert list(mine) == list(mass)[:2]  # the lag's axis comes last, as in estimate_mass.toml
    for vehicle, entry in VEHICLES.items():
        est = entry.get("estimate")
        if est is None:
            continue
        assert est["tau0"] == HARNESS.vehicle_tau(vehicle)
        assert est["tau_axis"] == HARNESS.tau_axis(est["tau0"])
        for law, e in est["laws"].items():
            assert e["method"] == DEFAULTS["method"] and e["budget"] == DEFAULTS["budget"], (vehicle, law)


def _report_f2() -> dict[tuple[str, str], float]:
    """Table f2 of docs/paper_reproduction.md: (law, DOF symbol) -> ratio."""
    text = (ROOT / "docs" / "paper_reproduction.md").read_text(encoding="utf-8")
    table = text.split("Table f2:", 1)[1].split("\n\n", 2)[1]
    out = {}
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        out[(cells[0], cells[1])] = float(cells[3])
    return out


@pytest.mark.skipif(
    "ardrone2" not in VEHICLES or "claim" not in VEHICLES.get("ardrone2", {}), reason="not stored"
)
def test_the_ardrone2_baseline_is_the_reports_claim_f():
    claim = VEHICLES["ardrone2"]["claim"]
    report = _report_f2()
    assert len(report) == 8
    for (law, symbol), ratio in report.items():
        dof = next(d for d, s in HARNESS.DOF_NAMES.items() if s == symbol)
        assert float(f"{claim['ratios'][law][dof]['ratio']:.4g}") == pytest.approx(ratio, abs=1e-12), (
            law,
            dof,
        )
    assert claim["seeds"] == 256 and claim["verdict"] == "reproduced"
