"""The paper-reproduction report: its tables match the data, its verdicts follow the data.

One module-scoped set of tiny sweeps (``tests/report_sweeps.py``) with the shapes of
sweeps/paper/*.toml (same roles, controllers and axes; 1 s flights, few seeds) is run once. Every sweep uses the same flight length
and a batch of 8 flights, so each (law, feedback) compiles once for the whole module: pid,
mfsmc_input, mfsmc_state and hosm. The perfect-feedback and r = 3 explanation sweeps, which would
each need their own compile, are left out: the report must cope with missing roles.

The numbers in the report's Markdown tables are parsed back and compared with values computed
here, independently of mfsmc_jax.report, from each folder's results.parquet. Edited copies of a
results table check that a contradiction of the paper flips the verdict.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from figure_review import reviewing
from report_sweeps import SWEEPS, TUNE, TUNE_BUDGET
from scipy import stats

from mfsmc_jax import report
from mfsmc_jax.cli import main
from mfsmc_jax.config import ConfigError
from mfsmc_jax.engine import sweep
from mfsmc_jax.report.claims.mfsmc_pair import SIMILAR_REL
from mfsmc_jax.report.claims.pid_vs_mfsmc import APPROACH_RATIO

pytestmark = pytest.mark.slow  # compiles several big kernels (see pyproject's markers)


@pytest.fixture(scope="module")
def dirs(tmp_path_factory) -> dict[str, Path]:
    """role -> results folder of its tiny sweep (run once per module)."""
    root = tmp_path_factory.mktemp("paper")
    out = {}
    for i, (role, body) in enumerate(SWEEPS.items()):
        cfg = root / f"cfg{i}.toml"
        cfg.write_text(f"# paper-claim: {role}\n# tiny test version of sweeps/paper\n{body}")
        folder = root / f"run{i:02d}"
        sweep.run_sweep(sweep.load_sweep(cfg), folder, progress=False, source=cfg)
        out[role] = folder
    from mfsmc_jax.config import tune as tcfg
    from mfsmc_jax.engine import tune as tune_engine
    from mfsmc_jax.outputs.tune import write_outputs

    cfg = root / "tune.toml"
    cfg.write_text(f"# paper-claim: pid_vs_mfsmc:tune\n{TUNE}")
    t = tcfg.load_tune(cfg, "pid", TUNE_BUDGET)
    folder = root / "tuned_pid"
    write_outputs(tune_engine.run(t), folder, {"mfsmc_jax": "test", "jax": "test"}, source=cfg)
    out["pid_vs_mfsmc:tune-pid"] = folder
    return out


@pytest.fixture(scope="module")
def rep(dirs, tmp_path_factory) -> report.Report:
    out = tmp_path_factory.mktemp("doc") / "report.md"
    return report.write_report(list(dirs.values()), out, figure_dir=False)


# --------------------------------------------------------------------------------------------
# helpers


def md_table(markdown: str, tid: str) -> list[dict[str, str]]:
    """The rows of the Markdown table captioned ``Table <tid>:`` as dicts (header -> cell)."""
    lines = markdown.splitlines()
    start = next(i for i, l in enumerate(lines) if l.startswith(f"Table {tid}:"))
    rows = []
    for line in lines[start + 1 :]:
        if not line.strip() and not rows:
            continue
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    header, body = rows[0], rows[2:]
    assert set(rows[1]) == {"---"}
    # duplicate headers ("±") get the previous column's name as a suffix
    names, last = [], ""
    for h in header:
        names.append(f"{last} ±" if h == "±" else h)
        last = h if h != "±" else last
    return [dict(zip(names, r)) for r in body]


def close(cell: str, value: float, digits: int = 4) -> bool:
    """A printed number (``digits`` significant digits) equals ``value`` to its precision."""
    if cell == "n/a":
        return not np.isfinite(value)
    x = float(cell)
    return math.isclose(x, value, rel_tol=0.6 * 10 ** (1 - digits), abs_tol=1e-12)


def t_half(x) -> float:
    x = np.asarray(x, float)
    return stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)


def results(folder: Path) -> pd.DataFrame:
    return pd.read_parquet(folder / "results.parquet")


def verdict_of(r: report.Report, key: str) -> str:
    return next(c.verdict for c in r.claims if c.claim.key == key)


# --------------------------------------------------------------------------------------------
# identification and layout


def test_every_folder_is_found_by_its_marker(rep, dirs):
    assert set(rep.runs) == set(dirs)
    assert all(run.found_by == "marker" for run in rep.runs.values())
    assert [c.claim.letter for c in rep.claims] == list("abcdef") + ["f′", "g", "h"]
    for c in rep.claims:
        if c.claim.key == "error_budget":  # its sweeps are not in this tiny set
            assert c.verdict == report.NOT_EVALUATED
            continue
        # the verdict is the rule of mfsmc_jax.report.claim applied to the checks that ran,
        # written out here: every one passed, some passed, none passed
        ran = [k.passed for k in c.checks if k.passed is not None]
        assert ran, c.claim.key  # an evaluated claim ran at least one check
        expected = report.REPRODUCED if all(ran) else report.PARTLY if any(ran) else report.NOT_REPRODUCED
        assert c.verdict == expected, (c.claim.key, ran)
        assert f"## ({c.claim.letter}) " in rep.markdown
        assert f"**Verdict: {c.shown_verdict}.**" in rep.markdown
    # the Sweeps table says which plant model each sweep flew (all of these: the paper's)
    sweeps = rep.markdown.split("## Sweeps\n", 1)[1].split("\n## ", 1)[0]
    header, *rows = [line for line in sweeps.splitlines() if line.startswith("| ")]
    column = [c.strip() for c in header.strip("|").split("|")].index("kinematics")
    assert {[c.strip() for c in r.strip("|").split("|")][column] for r in rows} == {"euler_rates"}


def test_report_starts_with_the_commands_that_regenerate_it(rep, dirs):
    head = rep.markdown.split("## Summary")[0]
    block = head.split("```sh\n")[1].split("```")[0].splitlines()
    sweeps_, last = block[:-1], block[-1]
    assert len(sweeps_) == len(dirs)
    for role, folder in dirs.items():
        command = "mfsmc-jax tune " if ":tune-" in role else "mfsmc-jax sweep "
        assert any(f"--out {folder}" in line and line.startswith(command) for line in sweeps_)
    assert last.startswith("mfsmc-jax report ") and "--out" in last and "--no-figures" in last
    for folder in dirs.values():
        assert str(folder) in last


def test_missing_roles_are_reported_not_guessed(rep):
    hosm = next(c for c in rep.claims if c.claim.key == "hosm")
    # no perfect-feedback sweep: the check that needs it is left out, not failed
    assert any(k.passed is None for k in hosm.checks)
    assert "not run (roles `hosm:r3`, `hosm:r3-true`)" in rep.markdown


def test_verdicts_from_partial_inputs_are_marked(rep, dirs):
    """A claim whose sweeps were not all given says so next to its verdict and lists them; a
    claim with every sweep given is not marked."""
    for c in rep.claims:
        names = {r.name for r in c.missing}
        roles = [r for r in report.ROLES.values() if r.claim == c.claim.key]
        expected = {r.name for r in roles} - set(dirs)
        assert names == expected
        in_verdict = {r.name for r in roles if r.verdict} - set(dirs)
        marked = "partial inputs" in c.shown_verdict
        assert marked == (bool(in_verdict) and c.verdict != report.NOT_EVALUATED), c.claim.key
        if in_verdict and c.verdict != report.NOT_EVALUATED:
            assert f"{len(in_verdict)} of its sweeps missing" in c.shown_verdict
        assert all(f"`{n}`" in rep.markdown for n in expected)
    assert {c.claim.key for c in rep.claims if "partial" not in c.shown_verdict} >= {
        "mfsmc_pair",
        "pid_vs_mfsmc",
    }
    # claim (f) lacks only the tune folders of the MFSMC laws, which no check reads
    f = next(c for c in rep.claims if c.claim.key == "pid_vs_mfsmc")
    assert {r.name for r in f.missing} == {"pid_vs_mfsmc:tune-mfsmc_input", "pid_vs_mfsmc:tune-mfsmc_state"}


def test_folder_name_identifies_a_folder_without_marker(dirs, tmp_path):
    copy = tmp_path / "mfsmc_pair"
    shutil.copytree(dirs["mfsmc_pair"], copy)
    (copy / "sweep.toml").unlink()
    run = report.load_run(copy)
    assert run.role.name == "mfsmc_pair" and run.found_by == "folder name"


def test_unknown_or_inconsistent_folders_are_errors(dirs, tmp_path):
    nameless = tmp_path / "something"
    shutil.copytree(dirs["mfsmc_pair"], nameless)
    (nameless / "sweep.toml").unlink()
    with pytest.raises(ConfigError, match="cannot tell which claim"):
        report.load_run(nameless)
    wrong = tmp_path / "wrong"
    shutil.copytree(dirs["mfsmc_pair"], wrong)
    (wrong / "sweep.toml").write_text("# paper-claim: pid_offset\n")
    with pytest.raises(ConfigError, match="controllers pid missing.*grid axes"):
        report.load_run(wrong)
    with pytest.raises(ConfigError, match="given twice"):
        report.load_runs([dirs["hosm"], dirs["hosm"]])


def test_cli_writes_report_and_small_figures(dirs, tmp_path, capsys, monkeypatch):
    out = tmp_path / "docs" / "paper.md"
    with reviewing(monkeypatch) as seen:  # every report figure: tests/figure_review.py
        assert main(["report", *map(str, dirs.values()), "--out", str(out)]) == 0
    assert len(seen) == 3 and not {f: p for f, p in seen if p}
    text = out.read_text()
    captured = capsys.readouterr()
    printed = captured.out
    assert "wrote" in printed and "(a) PID attitude offset" in printed
    assert "warning:" in captured.err and "hosm:r3" in captured.err  # the missing inputs named
    assert (
        "mfsmc-jax sweep sweeps/paper/hosm-r3.toml --out out/paper/hosm-r3" in captured.err
    )  # how to make them
    pngs = sorted((tmp_path / "docs" / "img" / "report").glob("*.png"))
    assert {p.name for p in pngs} == {"pid_offset.png", "lambda.png", "pid_vs_mfsmc.png"}
    assert all(p.stat().st_size < 150_000 for p in pngs)
    for p in pngs:
        assert f"](img/report/{p.name})" in text


def test_cli_refuses_a_folder_without_results(tmp_path, capsys):
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r.md")]) == 2
    assert "no results.parquet" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# the tables match the data


def test_table_a1_pid_offsets_match_results(rep, dirs):
    t = results(dirs["pid_offset"])
    t = t[~t["diverged"]]
    rows = md_table(rep.markdown, "a1")
    assert len(rows) == 4
    for row in rows:
        scale, tau = float(row["bias scale"]), float(row["cf_tau [s]"])
        g = t[(t["sensors.gyro_bias_scale"] == scale) & (t["estimator.cf_tau"] == tau)]
        assert close(row["predicted [rad]"], -tau * 0.01 * scale)
        for a, sym in (("phi", "φ"), ("theta", "θ"), ("psi", "ψ")):
            assert close(row[f"final {sym}"], g[f"final_{a}"].mean()), (row, a)
            assert close(row[f"final {sym} ±"], t_half(g[f"final_{a}"]), digits=2)
        est = max(g[f"rms_est_{a}"].mean() for a in ("phi", "theta", "psi"))
        assert close(row["est. RMS max(φ,θ,ψ) [rad]"], est)
        k = int((g["status"] == "stable").sum())
        ci = stats.binomtest(k, len(g)).proportion_ci(method="wilson")  # scipy's Wilson interval
        assert row["stable"] == f"{k}/{len(g)} [{ci.low:.2g}, {ci.high:.2g}]"


def test_table_b1_paired_differences_match_results(rep, dirs):
    t = results(dirs["mfsmc_pair"])
    a = t[t.controller == "mfsmc_input"].set_index("flight")
    b = t[t.controller == "mfsmc_state"].set_index("flight")
    keep = ~a["diverged"] & ~b["diverged"]
    a, b = a[keep], b[keep]
    rows = {r["metric"]: r for r in md_table(rep.markdown, "b1")}
    for m in ("rms_z", "rms_phi", "rms_theta", "rms_psi"):
        d = (a[m] - b[m]).to_numpy()
        scale = (a[m].abs() + b[m].abs()).mean() / 2
        assert close(rows[m]["input mean"], a[m].mean())
        assert close(rows[m]["state mean"], b[m].mean())
        assert close(rows[m]["difference"], d.mean())
        assert close(rows[m]["difference ±"], t_half(d), digits=2)
        assert close(rows[m]["relative [%]"], 100 * d.mean() / scale, digits=3)
        rel_ok = abs(d.mean() / scale) + t_half(d) / scale <= SIMILAR_REL
        assert rows[m]["similar"] == ("yes" if rel_ok else "no")


def test_table_c1_offsets_match_results(rep, dirs):
    t = results(dirs["mfsmc_offset"])
    t = t[~t["diverged"]]
    rows = md_table(rep.markdown, "c1")
    assert len(rows) == 6
    sym = {"φ": "phi", "θ": "theta", "ψ": "psi"}
    for row in rows:
        g = t[t.controller == row["law"]]
        a = sym[row["angle"]]
        on, off = g[g["sensors.gyro_bias_scale"] == 1.0], g[g["sensors.gyro_bias_scale"] == 0.0]
        assert close(row["with bias [rad]"], on[f"final_{a}"].mean())
        assert close(row["without bias [rad]"], off[f"final_{a}"].mean())
        present = abs(on[f"final_{a}"].mean()) >= 1e-3 and abs(on[f"final_{a}"].mean()) > t_half(
            on[f"final_{a}"]
        )
        assert row["present with"] == ("yes" if present else "no")


def test_table_d1_counts_at_paper_conditions_match_results(rep, dirs):
    pooled = []
    for role, col in (("lambda:delay", "delay.input"), ("lambda:noise", "sensors.noise_scale")):
        t = results(dirs[role])
        want = 0.003 if col == "delay.input" else 1.0
        pooled.append(t[np.isclose(t[col], want)])
    pooled = pd.concat(pooled)
    rows = md_table(rep.markdown, "d1")
    assert len(rows) == 2 * 3
    for row in rows:
        g = pooled[(pooled.controller == row["law"]) & (pooled["mfsmc.lam"] == float(row["λ"]))]
        n = len(g)
        assert int(row["flights"]) == n == 4
        for cls in ("stable", "marginal", "unstable"):
            assert row[cls].startswith(f"{(g['status'] == cls).sum()}/{n} ")
        counts = g["status"].value_counts()
        over_half = [c for c in counts.index if counts[c] * 2 > n]  # the rule, counted here
        assert row["class"] == (over_half[0] if over_half else "mixed")


def test_table_f2_ratios_match_results(rep, dirs):
    t = results(dirs["pid_vs_mfsmc"])
    pid = t[t.controller == "pid"].set_index("flight")
    rows = md_table(rep.markdown, "f2")
    assert len(rows) == 2 * 4
    sym = {"z": "z", "φ": "phi", "θ": "theta", "ψ": "psi"}
    for row in rows:
        m = t[t.controller == row["law"]].set_index("flight")
        keep = ~pid["diverged"] & ~m["diverged"]
        d = sym[row["DOF"]]
        ratio = m.loc[keep, f"rms_{d}"].mean() / pid.loc[keep, f"rms_{d}"].mean()
        assert row["pairs"].startswith(f"{keep.sum()} of {len(pid)}")
        assert f"{len(pid) - keep.sum()} (" in row["pairs"] and "with a diverged flight" in row["pairs"]
        assert close(row["ratio"], ratio)
        assert float(row["CI low"]) <= float(row["ratio"]) <= float(row["CI high"])
        ok = float(row["CI high"]) <= APPROACH_RATIO
        assert row["approaches or exceeds"] == ("yes" if ok else "no")


def test_claim_f_second_pid_row_and_its_ratios_match_results(rep, dirs):
    t = results(dirs["pid_vs_mfsmc"])
    pp = results(dirs["pid_vs_mfsmc:pole_placement"]).set_index("flight")
    rows = {(r["law"], r["DOF"]): r for r in md_table(rep.markdown, "f1")}
    sym = {"z": "z", "φ": "phi", "θ": "theta", "ψ": "psi"}
    for s_, d in sym.items():
        row = rows[("pid (pole placement)", s_)]
        assert close(row["mean"], pp.loc[~pp["diverged"], f"rms_{d}"].mean())
    rows = md_table(rep.markdown, "f3")
    assert len(rows) == 2 * 4
    for row in rows:
        m = t[t.controller == row["law"]].set_index("flight")
        keep = ~pp["diverged"] & ~m["diverged"]
        d = sym[row["DOF"]]
        assert close(row["ratio"], m.loc[keep, f"rms_{d}"].mean() / pp.loc[keep, f"rms_{d}"].mean())
    assert "pole-placement PID (Table f3) to the loop-shaped PID" in rep.markdown or (
        "the same conclusions hold in every DOF" in rep.markdown
    )


def _ratio(m: pd.DataFrame, p: pd.DataFrame, d: str) -> float:
    keep = ~p["diverged"] & ~m["diverged"]
    return m.loc[keep, f"rms_{d}"].mean() / p.loc[keep, f"rms_{d}"].mean()


def test_claim_f_against_the_accepted_altitude_pid(rep, dirs):
    """Table f5 (in the verdict: one check per law and DOF) and Table f6 (mass uncertainty, both
    PIDs) recomputed from the folders."""
    sym = {"z": "z", "φ": "phi", "θ": "theta", "ψ": "psi"}
    t = results(dirs["pid_vs_mfsmc"])
    ht = results(dirs["pid_vs_mfsmc:hover_thrust"]).set_index("flight")
    rows = md_table(rep.markdown, "f5")
    assert len(rows) == 2 * 4
    for row in rows:
        m = t[t.controller == row["law"]].set_index("flight")
        assert close(row["ratio"], _ratio(m, ht, sym[row["DOF"]]))
        assert row["approaches or exceeds"] == ("yes" if float(row["CI high"]) <= APPROACH_RATIO else "no")
    f = next(c for c in rep.claims if c.claim.key == "pid_vs_mfsmc")
    accepted = [c for c in f.checks if "accepted altitude gains" in c.text]
    assert len(accepted) == 2 * 4 and "MFSMC can approach or exceed PID' z:" in rep.markdown
    mass = results(dirs["pid_vs_mfsmc:mass"])
    pids = {
        "pid": mass[mass.controller == "pid"].set_index("flight"),
        "pid (hover-thrust z)": results(dirs["pid_vs_mfsmc:mass-hover_thrust"]).set_index("flight"),
    }
    rows = md_table(rep.markdown, "f6")
    assert len(rows) == 2 * 2 * 4
    for row in rows:
        m = mass[mass.controller == row["law"]].set_index("flight")
        assert close(row["ratio"], _ratio(m, pids[row["PID"]], sym[row["DOF"]]))


def test_claim_f_tuning_table_matches_the_tune_folder(rep, dirs):
    import json

    folder = dirs["pid_vs_mfsmc:tune-pid"]
    m = json.loads((folder / "manifest.json").read_text())
    held = pd.read_parquet(folder / "holdout.parquet")
    (row,) = md_table(rep.markdown, "f4")
    assert row["law"] == "pid" and int(row["flights used"]) == TUNE_BUDGET == m["flights_used"]
    assert int(row["flights to 90%"]) == m["effort"]["90"] and int(row["held-out flights"]) == 4
    start, tuned = (float(x) for x in row["cost (held out)"].split(" -> "))
    assert close(str(start), held[held.gains == "start"]["cost"].mean())
    assert close(str(tuned), held[held.gains == "tuned"]["cost"].mean())
    # the held-out flights fly their own noise stream (streams.HOLDOUT_NOISE), not the sweep's:
    # with the same seed, scenario and start gains, none equals pid_vs_mfsmc's flight of its id
    main_pid = results(dirs["pid_vs_mfsmc"]).query("controller == 'pid' and flight < 4").set_index("flight")
    own = held[held.gains == "start"].set_index("flight")
    for col in ("rms_z", "rms_phi", "max_theta", "final_psi"):
        assert np.all(own[col].to_numpy() != main_pid.loc[own.index, col].to_numpy())


def test_robustness_section_reads_each_value_as_the_claims_main_sweep(rep, dirs, tmp_path):
    """The robustness line of claim (b) over kt: each value's verdict is the one the claim
    gives to a main-role folder holding only that value's flights (kt column at the default),
    and the section and the summary column show it."""
    from mfsmc_jax.report.claims import mfsmc_pair

    line = next(r for r in rep.robustness if r.target.claim == "mfsmc_pair").lines[0]
    assert [p.value for p in line.points] == [0.25, 1.0]
    src = dirs["robust:mfsmc_pair.kt"]
    for p in line.points:
        folder = edited_copy(src, tmp_path / f"kt{p.value}", lambda t, v=p.value: None)
        t = pd.read_parquet(folder / "results.parquet")
        t = t[np.isclose(t["plant.kt"], p.value)].assign(**{"plant.kt": 0.25})
        t.to_parquet(folder / "results.parquet")
        toml = folder / "sweep.toml"
        toml.write_text(
            toml.read_text().replace("# paper-claim: robust:mfsmc_pair.kt", "# paper-claim: mfsmc_pair")
        )
        alone = report.load_run(folder)
        assert alone.role.name == "mfsmc_pair"
        assert mfsmc_pair.evaluate({"mfsmc_pair": alone}).verdict == p.verdict
    assert "## How robust are these conclusions" in rep.markdown
    rows = md_table(rep.markdown, "r-mfsmc_pair")
    assert rows[0]["constant"] == "drag kt [kg/s]" and rows[0]["default"] == "0.25"
    head = rep.markdown.split("## Summary\n\n")[1].splitlines()[0]
    assert head.endswith("| across the unknowns |")


def test_summary_counts_match_the_checks(rep):
    rows = md_table("Table s: x\n\n" + rep.markdown.split("## Summary\n\n")[1], "s")
    for row, c in zip(rows, rep.claims):
        assert row["verdict"] == f"**{c.shown_verdict}**"
        done = [k for k in c.checks if k.passed is not None]
        assert row["checks passed"] == f"{sum(k.passed for k in done)}/{len(done)}"


# --------------------------------------------------------------------------------------------
# the verdicts follow the data


def edited_copy(src: Path, dst: Path, edit) -> Path:
    shutil.copytree(src, dst)
    t = pd.read_parquet(dst / "results.parquet")
    edit(t)
    t.to_parquet(dst / "results.parquet", index=False)
    return dst


def settle_pid(t: pd.DataFrame, sign: float, est: float, axes=("phi", "theta", "psi")) -> None:
    """Make every PID flight settle at sign * tau * b on ``axes`` (and exactly on the others)."""
    pred = -t["estimator.cf_tau"] * 0.01 * t["sensors.gyro_bias_scale"]
    rng = np.random.default_rng(0)
    for a in ("phi", "theta", "psi"):
        s = sign if a in axes else 1.0
        t[f"final_{a}"] = s * pred + 1e-5 * rng.standard_normal(len(t))
        t[f"rms_est_{a}"] = est
        t[f"osc_{a}"] = 0.0
    t["osc_z"] = 0.0
    t["diverged"] = False


def test_pid_offset_verdict_follows_the_data(dirs, tmp_path):
    agree = edited_copy(dirs["pid_offset"], tmp_path / "agree", lambda t: settle_pid(t, 1.0, 0.0))
    assert verdict_of(report.build_report([agree]), "pid_offset") == report.REPRODUCED
    # the offset has the wrong sign and the estimates are not driven to zero: every check fails
    contra = edited_copy(dirs["pid_offset"], tmp_path / "contra", lambda t: settle_pid(t, -1.0, 0.05))
    r = report.build_report([contra])
    assert verdict_of(r, "pid_offset") == report.NOT_REPRODUCED
    assert "**not reproduced (partial inputs" in r.markdown.split("## How to read")[0]  # one folder of three
    # only yaw wrong: partly
    part = edited_copy(dirs["pid_offset"], tmp_path / "part", lambda t: settle_pid(t, -1.0, 0.0, ("psi",)))
    assert verdict_of(report.build_report([part]), "pid_offset") == report.PARTLY


def test_mfsmc_pair_verdict_flips_when_the_laws_differ(dirs, tmp_path):
    def split(t: pd.DataFrame) -> None:
        inp = t["controller"] == "mfsmc_input"
        for m in ("rms_z", "rms_phi", "rms_theta", "rms_psi"):
            t.loc[inp, m] *= 2.0
        t.loc[inp, "osc_phi"] = 1.0  # the input-based law oscillates: marginal, the other not
        t.loc[~inp, ["osc_z", "osc_phi", "osc_theta", "osc_psi"]] = 0.0
        t["diverged"] = False

    r = report.build_report([edited_copy(dirs["mfsmc_pair"], tmp_path / "mfsmc_pair", split)])
    assert verdict_of(r, "mfsmc_pair") == report.NOT_REPRODUCED
    rows = {x["metric"]: x for x in md_table(r.markdown, "b1")}
    assert all(rows[m]["similar"] == "no" for m in ("rms_z", "rms_phi", "rms_theta", "rms_psi"))


def _lambda_classes(mapping, odd=None):
    """An edit that gives every flight at λ the class ``mapping[λ]``; ``odd = (λ, class)``: then
    the first flight of each law at that λ and the paper's conditions gets that class instead."""

    def set_class(t: pd.DataFrame, sel, cls: str) -> None:
        t.loc[sel, "diverged"] = cls == "unstable"
        t.loc[sel, ["osc_z", "osc_phi", "osc_theta", "osc_psi"]] = 1.0 if cls == "marginal" else 0.0

    def edit(t: pd.DataFrame) -> None:
        for lam, cls in mapping.items():
            set_class(t, t["mfsmc.lam"] == lam, cls)
        if odd is not None:
            col = "delay.input" if "delay.input" in t else "sensors.noise_scale"
            at = (t["mfsmc.lam"] == odd[0]) & np.isclose(t[col], 0.003 if col == "delay.input" else 1.0)
            first = t[at].groupby("controller").head(1).index
            set_class(t, t.index.isin(first), odd[1])

    return edit


def _lambda_report(dirs, folder: Path, edit_delay, edit_noise=None) -> str:
    given = [edited_copy(dirs["lambda:delay"], folder / "lambda-delay", edit_delay)]
    if edit_noise is not None:
        given.append(edited_copy(dirs["lambda:noise"], folder / "lambda-noise", edit_noise))
    return verdict_of(report.build_report(given), "lambda")


def test_lambda_verdict_follows_the_classes(dirs, tmp_path):
    paper = _lambda_classes({1.0: "stable", 2.0: "marginal", 3.0: "unstable"})
    # 4 flights per λ at the paper's conditions (2 seeds in each sweep): 4/4 -> Wilson [0.51, 1]
    assert _lambda_report(dirs, tmp_path / "a", paper, paper) == report.REPRODUCED
    flipped = _lambda_classes({1.0: "unstable", 2.0: "stable", 3.0: "stable"})
    assert _lambda_report(dirs, tmp_path / "c", flipped, flipped) == report.NOT_REPRODUCED


def test_lambda_verdict_reads_the_wilson_interval(dirs, tmp_path):
    """The same classes (the point rule) but too few flights to tell at 95%: the checks fail."""
    paper = _lambda_classes({1.0: "stable", 2.0: "marginal", 3.0: "unstable"})
    # one sweep: 2 flights per λ, 2/2 stable is "stable" but its Wilson lower bound is 0.34
    assert _lambda_report(dirs, tmp_path / "one", paper) == report.NOT_REPRODUCED
    # 3 of 4 stable at λ = 1: the class is stable, the interval [0.30, 0.95] does not exclude 0.5
    odd = _lambda_classes({1.0: "stable", 2.0: "marginal", 3.0: "unstable"}, odd=(1.0, "unstable"))
    r = report.build_report(
        [
            edited_copy(dirs["lambda:delay"], tmp_path / "odd" / "lambda-delay", paper),
            edited_copy(dirs["lambda:noise"], tmp_path / "odd" / "lambda-noise", odd),
        ]
    )
    assert verdict_of(r, "lambda") == report.PARTLY
    rows = [row for row in md_table(r.markdown, "d1") if row["λ"] == "1"]
    assert rows and all(row["class"] == "stable" and row["stable"].startswith("3/4 ") for row in rows)
    assert "λ = 1 works (mostly stable): stable, stable 3/4 [0.3, 0.95]" in r.markdown


# --------------------------------------------------------------------------------------------
# statistics


def test_statistics_helpers():
    x = np.array([1.0, 2.0, 4.0, 7.0])
    e = report.mean_ci(x)
    assert e.mean == pytest.approx(3.5) and e.half == pytest.approx(t_half(x))
    assert math.isnan(report.mean_ci([1.0]).half)
    for k, n in ((8, 8), (0, 5), (3, 7), (40, 100)):  # against scipy's Wilson interval
        ci = stats.binomtest(k, n).proportion_ci(method="wilson")
        assert report.wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    assert report.group_class(["stable", "marginal", "marginal", "stable"]) == "mixed"
    assert report.group_class(["stable", "stable", "unstable"]) == "stable"
    r, lo, hi = report.ratio_ci(np.array([1.0, 2.0, 3.0]), np.array([2.0, 4.0, 6.0]))
    assert r == pytest.approx(0.5) and lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    assert report.verdict([report.Check("a", True), report.Check("b", None)]) == report.REPRODUCED
    assert report.verdict([report.Check("a", True), report.Check("b", False)]) == report.PARTLY
    assert report.verdict([report.Check("a", False)]) == report.NOT_REPRODUCED
    assert report.verdict([report.Check("a", None)]) == report.NOT_EVALUATED


def test_ratio_ci_against_the_delta_method_on_paired_noisy_rows():
    """mean(num) / mean(den) with its paired bootstrap interval, on rows whose ratio varies: for
    400 rows the percentile bootstrap is the delta method's ``R -+ 1.96 se``,
    ``se = sd(num - R den) / (sqrt(n) mean(den))``, to within 15% of its half width (the
    bootstrap's 2,000 draws move an end by about 3%), and pairing makes it far narrower than the
    same rows unpaired would (num follows den here). Pass rule fixed before running."""
    rng = np.random.default_rng(20180112)
    n = 400
    den = rng.normal(4.0, 1.0, n)
    num = 0.5 * den + rng.normal(0.0, 0.2, n)
    r, lo, hi = report.ratio_ci(num, den)
    R = num.mean() / den.mean()
    se = (num - R * den).std(ddof=1) / (math.sqrt(n) * den.mean())
    half = 1.96 * se
    assert r == pytest.approx(R, rel=1e-12)
    assert lo == pytest.approx(R - half, abs=0.15 * half) and hi == pytest.approx(R + half, abs=0.15 * half)
    unpaired = 2 * 1.96 * math.sqrt(num.var(ddof=1) + R**2 * den.var(ddof=1)) / (math.sqrt(n) * den.mean())
    assert hi - lo < 0.5 * unpaired
