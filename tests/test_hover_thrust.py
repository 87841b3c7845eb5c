"""The altitude loop against a 15% hover-thrust mismatch (issue 22 item 7), judged by
``pid_design.HoverThrustCriteria`` (fixed before any of this was run).

Three independent views of the same response: the design's continuous equivalent
(``pid_design.hover_thrust_errors``), the python-control reference built from parameter values only
(``tests/altitude_loop_reference.py``), and the simulator (``analysis.hover_thrust``). Tolerances,
fixed before the comparisons were run: design model against the reference at the design's rotor
lag (``model.tau``) 0.02 m and 1 deg of phase margin (they differ by the lumping of the delays);
simulator against the reference at the plant's values 0.03 m (the reference has no sample holds
and a lumped delay); the stored random search finds no PID within the design's targets more than
5% better (in the score J) than the search the package ships.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from altitude_loop_reference import hover_thrust_step
from altitude_loop_reference import margins as ref_margins

from mfsmc_jax.analysis.hover_thrust import flown_hover_thrust
from mfsmc_jax.controllers import pid_design as D
from mfsmc_jax.params import SimConfig, default_params

P = default_params()
C = D.CRITERIA
GAINS = {"default": P.pid.z, "hover_thrust": D.HOVER_THRUST_Z}
SCALES = (1.0 - C.offset, 1.0 + C.offset)
STORED = Path(__file__).resolve().parents[1] / "benchmarks" / "hover_thrust.json"


@pytest.mark.parametrize("name", list(GAINS))
def test_design_model_matches_the_python_control_reference(name):
    g = GAINS[name]
    e = D.hover_thrust_errors(P, g)
    for i, scale in enumerate(SCALES):
        r = hover_thrust_step(P, g, scale, C.after, rotor_tau=P.model.tau)
        assert abs(r.peak - e.peak[i]) <= 0.02 and abs(r.late - e.late[i]) <= 0.02
    pm = ref_margins(P, g, rotor_tau=P.model.tau)[0]
    assert abs(pm - D.margins(D.channel_models(P)["z"], g).phase_margin) <= 1.0


def test_the_default_altitude_pid_is_not_accepted():
    """On both linear models: a 15% mismatch leaves the altitude error above the 0.25 m peak bound
    and above 0.05 m from 5 s on, for both signs."""
    e = D.hover_thrust_errors(P)
    assert not e.accepted and min(e.peak) > C.peak and min(e.late) > C.late
    for scale in SCALES:
        r = hover_thrust_step(P, P.pid.z, scale, C.after)
        assert r.peak > C.peak and r.late > C.late


def test_the_hover_thrust_gains_regenerate_and_meet_the_margins():
    grid = np.geomspace(0.3, 4.0, 40)  # hover_thrust_search's default crossovers
    wc = D.margins(D.channel_models(P)["z"], D.HOVER_THRUST_Z).crossover
    j = int(np.argmin(np.abs(np.log(grid / wc))))
    found = D.hover_thrust_search(P, crossovers=grid[j : j + 1])
    assert np.allclose(found.best[:3], D.HOVER_THRUST_Z[:3], rtol=1e-9)
    m = found.margins
    assert m.stable and m.phase_margin >= 45.0 and min(m.gain_margin_db, m.gain_margin_low_db) >= 6.0
    assert m.slowest_time_constant <= 5.0
    assert found.errors.score < D.hover_thrust_errors(P).score  # better than the default, not accepted
    assert not found.errors.accepted


def test_the_stored_search_is_current_and_no_pid_in_the_margins_does_much_better():
    s = json.loads(STORED.read_text())
    assert s["criteria"] == C._asdict()
    best = s["grid"]["best"]
    assert np.allclose([best["kp"], best["ki"], best["kd"]], D.HOVER_THRUST_Z[:3], rtol=1e-9)
    assert s["random"]["meet_targets"] > 50
    assert s["random"]["best_score"] >= 0.95 * s["grid"]["score"]


def test_the_simulator_matches_the_reference():
    """6 s noise-free hovers, both gain sets, both signs: one batch, one compile."""
    config = SimConfig(controller="pid", duration=6.0)
    flown = flown_hover_thrust(P, GAINS, C, config, kinds=("hover",))
    for name, g in GAINS.items():
        for scale in SCALES:
            f = flown[(name, "hover", scale)]
            r = hover_thrust_step(P, g, scale, C.after, horizon=6.0)
            assert abs(f.peak - r.peak) <= 0.03 and abs(f.late - r.late) <= 0.03
            assert not f.saturated
