"""The error budget of claim (f') (mfsmc_jax/report/claims/error_budget.py): its arithmetic on
tables whose values are known, its fair-comparison rule, and its shipped sweeps.

No flight is flown here (the budget reads sweep tables); the metric it reads for the estimate's
own error, ``rms_obs_<dof>``, is checked against a flight's trace in tests/test_prefilter.py and
against the NumPy reference in tests/test_reference_numpy.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax.config.sweep import load_sweep
from mfsmc_jax.names import DOFS
from mfsmc_jax.report.claims import error_budget as eb

ROOT = Path(__file__).resolve().parents[1]


def _table(rms: dict[str, list[float]], diverged: list[bool], obs: float = 0.0) -> pd.DataFrame:
    n = len(diverged)
    cols: dict = {"flight": np.arange(n), "diverged": diverged}
    for d in DOFS:
        cols[f"rms_{d}"] = rms.get(d, [0.1] * n)
        cols[f"rms_obs_{d}"] = [obs] * n
    return pd.DataFrame(cols)


def test_budget_adds_up_and_skips_diverged_flights():
    # the third flight diverged in every table: its (huge) RMS must not enter any mean
    as_is = _table({"phi": [0.07, 0.05, 9.0]}, [False, False, True], obs=0.04)
    filt = _table({"phi": [0.02, 0.02, 9.0]}, [False, False, True])
    true = _table({"phi": [0.01, 0.005, 9.0]}, [False, False, True])
    b = eb.budget(as_is, filt, true)["phi"]
    assert b["control"] == pytest.approx(0.0075)
    assert b["estimator"] == pytest.approx(0.02 - 0.0075)
    assert b["distortion"] == pytest.approx(0.06 - 0.02)
    assert b["total"] == pytest.approx(0.06)
    assert b["control"] + b["estimator"] + b["distortion"] == pytest.approx(b["total"])
    assert b["obs"] == pytest.approx(0.04)


def test_a_filter_that_hurts_gives_a_negative_increment():
    as_is = _table({"theta": [0.03, 0.03]}, [False, False])
    filt = _table({"theta": [0.04, 0.04]}, [False, False])
    true = _table({"theta": [0.01, 0.01]}, [False, False])
    b = eb.budget(as_is, filt, true)["theta"]
    assert b["distortion"] == pytest.approx(-0.01)
    assert b["control"] + b["estimator"] + b["distortion"] == pytest.approx(0.03)


def test_better_configuration_is_the_lower_mean():
    tables = {
        eb.AS_IS: _table({"phi": [0.07, 0.07]}, [False, False]),
        eb.FILTERED: _table({"phi": [0.02, 0.03]}, [False, False]),
    }
    assert eb._better(tables, "phi") == eb.FILTERED
    assert eb._better(tables, "z") == eb.AS_IS  # a tie keeps the estimate as is


@pytest.mark.parametrize("suffix", ["", "-filter", "-true"])
def test_shipped_sweeps_load_and_fly_claim_f_flights(suffix):
    sw = load_sweep(ROOT / "sweeps" / "paper" / f"error_budget{suffix}.toml")
    f = load_sweep(ROOT / "sweeps" / "paper" / "pid_vs_mfsmc.toml")
    assert (sw.seed, sw.seeds) == (f.seed, f.seeds)
    assert set(eb.LAWS) <= set(sw.controllers)
