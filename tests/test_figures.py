"""Every kind of figure the tool writes, drawn from synthetic data (no flight flown), read by
tests/figure_review.py: no legend over a title or over the data, 100 dpi or more, no text under
8 pt, every law told apart by its dash pattern or marker; the titles say what is drawn."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from figure_review import problems, reviewing
from test_plots import synthetic

from mfsmc_jax import plotting as plots
from mfsmc_jax.names import DOFS

LAWS3 = ("pid", "mfsmc_state", "mfsmc_input")
XS, YS = [0.0, 0.003, 0.006, 0.01], [0.0, 1.0, 2.0, 3.0]
TITLE = "quick: {}\n960 flights of pid, mfsmc_state, mfsmc_input, 20 seeds per grid point"


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    t = synthetic(lambda x, y: max(0.0, 1 - 60 * x - 0.1 * y), XS, YS, n=20, controllers=LAWS3)
    state = t["controller"] == "mfsmc_state"
    t.loc[t["controller"] == "mfsmc_input", "rms_phi"] = (
        t.loc[state, "rms_phi"].to_numpy() * 1.001
    )  # near-equal
    return t


def _trace(scale: float) -> pd.DataFrame:
    t = np.linspace(0.0, 2.0, 201)
    cols = {"t": t}
    for i, d in enumerate(DOFS):
        ref = 0.1 * (t > 0.5) * (i + 1)
        cols[d + "_ref"] = ref
        cols[d] = ref + scale * 0.01 * np.sin(5 * t + i)
        cols[d + "_est"] = cols[d] + 0.001
    return pd.DataFrame(cols)


def figures(table: pd.DataFrame):
    yield (
        "stability",
        plots.stability_map(table, "delay.input", "sensors.noise_scale", title=TITLE.format("stability")),
    )
    for stat in ("median", "p95"):
        title = TITLE.format(f"{stat} {plots.label('rms_phi')} per cell")
        yield (
            f"rms_{stat}",
            plots.rms_map(table, "delay.input", "sensors.noise_scale", "rms_phi", stat, title=title),
        )
    for kind in ("violin", "ecdf"):
        yield kind, plots.rms_distribution(table, "rms_phi", "controller", kind, title=TITLE.format(kind))
    yield "status", plots.status_bars(table, "controller", title=TITLE.format("status by controller"))
    traces = {law: _trace(1.0 + 0.001 * i) for i, law in enumerate(LAWS3)}  # laws that track alike
    yield "flights", plots.flight_figure(traces, title="pid, mfsmc_state, mfsmc_input; seed 0")


def test_every_sweep_figure_passes_the_review(table, tmp_path, monkeypatch):
    with reviewing(monkeypatch) as seen:
        for name, fig in figures(table):
            plots.save(fig, tmp_path / name)
    assert len(seen) == 7
    bad = {f: p for f, p in seen if p}
    assert not bad, bad


def test_margin_and_tune_figures_pass_the_review(tmp_path, monkeypatch):
    from mfsmc_jax.plotting.margin import margin_figure
    from mfsmc_jax.plotting.tune import convergence_figure

    lam = [0.5, 1.0, 2.0]
    rows = [
        dict(controller=law, **{"mfsmc.lam": v}, critical=c, critical_lo=c - 0.01, critical_hi=c + 0.01)
        for law, shift in (("mfsmc_state", 0.0), ("mfsmc_input", 0.001))  # near-equal laws
        for v, c in zip(lam, [0.2 + shift, 0.15 + shift, 0.1 + shift])
    ]
    margins = pd.DataFrame(rows).assign(
        crossing="found", stable_lo=1.0, stable_hi=0.0, flights=16, lin_critical=np.nan, lin_crossing="none"
    )
    n = np.arange(1, 9)
    history = pd.DataFrame(
        {
            "flights": 48 * n,
            "best_cost": 1 / n,
            "pop_mean": 2 / n,
            "pop_min": 1.1 / n,
            "pid.phi.kp": 0.5 + 0.01 * n,
        }
    )
    with reviewing(monkeypatch) as seen:
        margin_figure(
            margins, "delay.input", lo=0.0, hi=0.4, title="margins: critical input delay"
        ).figure.savefig(tmp_path / "m.png", dpi=150)
        convergence_figure(history, ["pid.phi.kp"], [0.0], [1.0], title="tune pid").figure.savefig(
            tmp_path / "t.png", dpi=150
        )
    assert len(seen) == 2 and not {f: p for f, p in seen if p}, seen


def test_the_review_catches_what_it_is_for():
    """A legend dropped on the title and on the curves, 6 pt text, two laws drawn alike."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.linspace(0, 1, 50)
    ax.plot(x, x, label="mfsmc_state")
    ax.plot(x, x * 1.01, label="mfsmc_input")
    ax.set_title("a title")
    ax.text(0.5, 0.5, "tiny", fontsize=6)
    ax.legend(loc="center")
    fig.legend(loc="upper center")
    found = " | ".join(problems(fig, 80))
    for part in ("80 dpi", "legend over the title", "legend over the data", "'tiny' at 6 pt", "drawn alike"):
        assert part in found, found


def test_the_report_ecdf_figure_passes_the_review(tmp_path, monkeypatch):
    from mfsmc_jax.report.claim import ClaimResult
    from mfsmc_jax.report.claims import pid_vs_mfsmc

    rng = np.random.default_rng(3)
    base = {d: rng.lognormal(-6, 0.3, 64) for d in DOFS}
    rms = {(law, d): base[d] * (1 + 0.001 * i) for i, law in enumerate(LAWS3) for d in DOFS}
    result = ClaimResult(pid_vs_mfsmc.CLAIM, [], [], [], [], "", {"laws": list(LAWS3), "rms": rms})
    with reviewing(monkeypatch) as seen:
        path = pid_vs_mfsmc.figure(result, tmp_path)
    assert path is not None and len(seen) == 1 and not seen[0][1], seen
