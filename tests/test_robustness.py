"""Claims (g) Fig. 1 and (h) the hardware pattern, and the report's robustness section, on
synthetic result tables (no flight is flown: the verdict logic is what is tested).

A synthetic run is a real sweep config (parsed, never run) with a hand-made results table: the
claims read only the table and the sweep's parameters. Each test sets data on both sides of a
tolerance fixed in the claim module and checks that the verdict, the drag range, the robustness
interval and the flipping value follow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax.config.sweep import load_sweep
from mfsmc_jax.report import markdown, robustness
from mfsmc_jax.report.claim import NOT_REPRODUCED, PARTLY, REPRODUCED
from mfsmc_jax.report.claims import ROLES, fig1, hardware
from mfsmc_jax.report.runs import Run

ANG = ("phi", "theta", "psi")


def make_run(tmp: Path, role: str, grid: dict, laws: list[str], seeds: int, columns, extra: str = "") -> Run:
    """A Run of ``role`` whose table has one row per (law, grid point, seed); ``columns(law,
    point, seed)`` gives the metric values of a row (a dict); ``extra``: scenario tables."""
    axes = "\n".join(f'"{k}" = {list(v)}' for k, v in grid.items())
    cfg = tmp / f"{role.replace(':', '-')}.toml"
    cfg.write_text(
        f"[scenario]\nduration = 10.0\n[scenario.metrics]\neval_start = 8.5\n{extra}[sweep]\n"
        f"controllers = {laws!r}\nseeds = {seeds}\n[sweep.grid]\n{axes}\n".replace("'", '"')
    )
    sw = load_sweep(cfg)
    keys = list(grid)
    points = [
        dict(zip(keys, vals))
        for vals in np.array(np.meshgrid(*grid.values(), indexing="ij")).reshape(len(keys), -1).T
    ]
    rows = []
    for law in laws:
        for i, pt in enumerate(points):
            for s in range(seeds):
                row = {
                    "controller": law,
                    "flight": i * seeds + s,
                    "seed": s,
                    **pt,
                    "status": "stable",
                    "diverged": False,
                }
                row.update(columns(law, pt, s))
                rows.append(row)
    return Run(
        ROLES.get(role) or robustness.ROLES[role],
        cfg,
        str(cfg.parent / role),
        pd.DataFrame(rows),
        {},
        sw,
        "marker",
    )


def fig1_tail(tail_of_kt):
    """Metric columns of a PID flight whose roll/pitch tail is ``tail_of_kt(kt)`` (yaw at -0.01),
    estimates at zero, a little seed scatter."""

    def cols(law, pt, s):
        kt = pt.get("plant.kt", 0.25)
        noise = pt.get("sensors.noise_scale", 1.0)
        out = {}
        for a in ANG:
            v = (tail_of_kt(kt) if a != "psi" else -0.01) * noise + 1e-4 * (s - 1.5)
            out.update({f"final_{a}": v, f"rms_{a}": abs(v), f"rms_est_{a}": 0.002})
        return out

    return cols


def drag_tail(kt: float) -> float:
    return -0.07 if kt < 0.3 else -0.011


def test_fig1_verdict_and_drag_range_follow_the_tail(tmp_path):
    run = make_run(tmp_path, "fig1", {"plant.kt": [0.1, 0.25, 0.5, 1.0]}, ["pid"], 4, fig1_tail(drag_tail))
    res = fig1.evaluate({"fig1": run})
    # at the default kt = 0.25 roll and pitch are 0.06 rad off: fail; yaw and the estimates pass
    assert [c.passed for c in res.checks] == [False, False, True, True]
    assert res.verdict == PARTLY
    assert "Fig. 1 is reproduced at kt = 0.5, 1 of 0.1, 0.25, 0.5, 1 kg/s" in " ".join(res.explain)
    assert "φ at kt = 0.5, 1; θ at kt = 0.5, 1; ψ at kt = 0.1, 0.25, 0.5, 1" in " ".join(res.explain)
    good = make_run(tmp_path, "fig1", {"plant.kt": [0.25]}, ["pid"], 4, fig1_tail(lambda kt: -0.0095))
    assert fig1.evaluate({"fig1": good}).verdict == REPRODUCED
    # the window RMS counts too: a tail at -0.01 at the end that rings (RMS 0.03) fails
    ringing = good.table.assign(rms_phi=0.03)
    assert fig1.evaluate({"fig1": Run(**{**good.__dict__, "table": ringing})}).checks[0].passed is False


def test_robustness_line_reuses_the_claims_verdict(tmp_path):
    """The fig1 main sweep has kt as an axis: the robustness line is read from it; the verdict
    at each kt is the claim's own, the interval and the flip follow."""
    main = make_run(tmp_path, "fig1", {"plant.kt": [0.1, 0.25, 0.5, 1.0]}, ["pid"], 4, fig1_tail(drag_tail))
    # noise doubles the tail: at noise 2 the roll tail is -0.02 at kt 0.25 ... use a good base
    noisy = make_run(
        tmp_path,
        "robust:fig1.noise",
        {"sensors.noise_scale": [0.5, 1.0, 2.0]},
        ["pid"],
        4,
        fig1_tail(lambda kt: -0.01),
    )
    out = {r.target.claim: r for r in robustness.evaluate({"fig1": main, "robust:fig1.noise": noisy})}
    r = out["fig1"]
    kt = next(ln for ln in r.lines if ln.unknown.short == "kt")
    assert [(p.value, p.verdict) for p in kt.points] == [
        (0.1, PARTLY),
        (0.25, PARTLY),
        (0.5, REPRODUCED),
        (1.0, REPRODUCED),
    ]
    assert r.default is not None and r.default.verdict == PARTLY
    assert kt.holds(PARTLY) == (0.1, 0.25)
    assert kt.flips(PARTLY)[0].value == 0.5
    # the noise column is hidden from the claim (set back to 1) but the flights differ: at
    # noise 2 the tail is -0.02 (fails), at 0.5 it is -0.005 (within the 0.005 tolerance)
    nz = next(ln for ln in r.lines if ln.unknown.short == "noise")
    assert [p.verdict for p in nz.points] == [REPRODUCED, REPRODUCED, PARTLY]
    sliced = robustness.at_value(noisy, "sensors.noise_scale", 2.0, ROLES["fig1"])
    assert set(sliced.table["sensors.noise_scale"]) == {1.0} and len(sliced.table) == 4
    assert "flips at kt 0.5: reproduced" in r.summary()
    assert robustness.changed_checks(kt.points[1], kt.points[2]) == [0, 1]
    assert {m for m in r.missing} == {"robust:fig1.tau_a", "robust:fig1.cf_tau", "robust:fig1.kr_lin"}


def test_joint_draw_is_read_at_the_nominal_constants(tmp_path):
    """A joint-sample folder sets the unknowns in its scenario: the claim must read its flights
    at the defaults (here kt, which the fig1 claim reads to pick its default point)."""
    main = make_run(tmp_path, "fig1", {"plant.kt": [0.25]}, ["pid"], 4, fig1_tail(lambda kt: -0.01))
    # the joint folder has no kt axis (a grid axis is needed here: noise at 1)
    world = make_run(
        tmp_path,
        "robust:fig1.joint0",
        {"sensors.noise_scale": [1.0]},
        ["pid"],
        4,
        fig1_tail(lambda kt: -0.07),
        extra="[scenario.plant]\nkt = 0.6\nkr_lin = 0.004\n",
    )
    assert float(world.sweep.params.plant.kt) == 0.6
    seen = robustness.at_defaults(world, ROLES["fig1"], list(robustness.UNKNOWNS.values()))
    assert float(seen.sweep.params.plant.kt) == 0.25 and float(seen.sweep.params.plant.kr_lin) == 0.0
    (r,) = [
        x
        for x in robustness.evaluate({"fig1": main, "robust:fig1.joint0": world})
        if x.target.claim == "fig1"
    ]
    (w,) = r.worlds
    assert w.values["kt"] == 0.6 and w.point.verdict == PARTLY  # the -0.07 tail fails roll and pitch
    assert r.default is not None and r.default.verdict == REPRODUCED
    assert "joint draws: the defaults' verdict in 0 of 1" in r.summary()


def test_robustness_section_and_summary_column_render(tmp_path):
    main = make_run(tmp_path, "fig1", {"plant.kt": [0.1, 0.25, 0.5]}, ["pid"], 4, fig1_tail(drag_tail))
    rob = robustness.evaluate({"fig1": main})
    claims = [fig1.evaluate({"fig1": main})]
    blocks = robustness.render(rob, claims, {"fig1": main})
    text = "\n".join(blocks)
    assert "Table r-fig1:" in text and "| drag kt [kg/s] | 0.25 | another vehicle's model |" in text
    md = markdown.render(
        claims,
        {"fig1": main},
        {},
        ["mfsmc-jax report x"],
        [],
        tmp_path,
        columns=[("across the unknowns", robustness.summary_cells(rob))],
        sections=[("How robust are these conclusions", blocks, [])],
    )
    assert "## How robust are these conclusions" in md
    summary = md.split("## Summary\n\n")[1].split("\n\n")[0].splitlines()
    assert summary[0].endswith("| across the unknowns |")
    assert "flips at kt 0.5: reproduced" in summary[2]


def hardware_cols(pattern_from: float):
    """PID / state MFSMC RMS at a degradation level ``x``: from ``pattern_from`` on, MFSMC is
    better in z and worse in roll and pitch, and everything is 5x the nominal."""

    def cols(law, pt, s):
        x = pt["sensors.noise_scale"]
        bad = x >= pattern_from
        k = 5.0 if bad else 1.0
        jitter = 1.0 + 0.01 * s
        if law == "pid":
            z, att = 0.10, 0.02
        else:
            z, att = (0.05, 0.04) if bad else (0.09, 0.019)
        return {"rms_z": z * k * jitter, "rms_phi": att * k * jitter, "rms_theta": att * k * jitter}

    return cols


def test_hardware_pattern_needs_all_four_conditions(tmp_path):
    grid = {"sensors.noise_scale": [1.0, 3.0, 10.0]}
    run = make_run(tmp_path, "hardware:noise", grid, ["pid", "mfsmc_state"], 6, hardware_cols(10.0))
    res = hardware.evaluate({"hardware:noise": run})
    assert [c.passed for c in res.checks] == [True]
    assert "(first at 10)" in res.checks[0].text and res.verdict == REPRODUCED
    # not poor enough: the same ratios at only 1.5x the nominal RMS
    mild = run.table.copy()
    hot = mild["sensors.noise_scale"] >= 10.0
    for c in ("rms_z", "rms_phi", "rms_theta"):
        mild.loc[hot, c] = mild.loc[hot, c] * 1.5 / 5.0
    res = hardware.evaluate({"hardware:noise": Run(**{**run.__dict__, "table": mild})})
    assert [c.passed for c in res.checks] == [False]
    assert (
        "The ratios alone (conditions 1-3, without 'both poorly') at: all sensor noise 10" in res.explain[0]
    )
    # the pattern already at the nominal: the degradation does not produce it
    run0 = make_run(tmp_path, "hardware:noise", grid, ["pid", "mfsmc_state"], 6, hardware_cols(0.0))
    res0 = hardware.evaluate({"hardware:noise": run0})
    assert res0.checks[0].passed is False and res0.verdict == NOT_REPRODUCED


@pytest.mark.parametrize("short", [*robustness.UNKNOWNS, "joint*"])
def test_every_robustness_config_matches_its_role(short):
    """Each shipped sweeps/paper/robust/*.toml parses, names a known role by its marker, and has
    the grid axes that role requires (the report would refuse it otherwise)."""
    from mfsmc_jax.report.runs import MARKER

    files = sorted(Path("sweeps/paper/robust").glob(f"*.{short}.toml"))
    assert files
    for f in files:
        (name,) = MARKER.findall(f.read_text())
        role = robustness.ROLES[name]
        sw = load_sweep(f)
        assert set(role.axes) <= {a.path for a in sw.grid}
        assert set(role.controllers) <= set(sw.controllers)
