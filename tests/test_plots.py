"""Figures of sweep results: what is drawn (arrays, contours, labels, counts), not pixels.

Synthetic tables with a known answer (stability a known function of the axes) check the maps,
the 50 % contour and the distributions; one tiny real sweep (one law, 0.5 s flights, 12 flights,
run once per module) checks the maps against the table and the ``plot`` command end to end.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from figure_review import reviewing
from matplotlib.collections import QuadMesh
from matplotlib.contour import ContourSet

from mfsmc_jax import cli
from mfsmc_jax import plotting as plots
from mfsmc_jax.config import ConfigError
from mfsmc_jax.engine import sweep
from mfsmc_jax.engine.flights import trace_sweep_flights
from mfsmc_jax.engine.results import load_results
from mfsmc_jax.plotting.maps import HATCHES

SEED = 20180112

TINY = """
[scenario]
duration = 0.5
[sweep]
controllers = ["pid"]
seeds = 2
seed = 7
chunk_size = 12
[sweep.grid]
"delay.input" = [0.0, 0.005]
"sensors.noise_scale" = [0.5, 1.0, 2.0]
"""


def synthetic(
    fraction, xs, ys, n: int = 10, controllers=("pid", "mfsmc_state"), metric=None, bad: str = "unstable"
) -> pd.DataFrame:
    """A results table with ``round(n * fraction(x, y))`` of the ``n`` seeds of each cell stable.

    The others are ``bad`` (diverged when ``bad`` is unstable); ``metric(x, y, seed)`` fills
    ``rms_phi`` (default: a seeded draw).
    """
    rng = np.random.default_rng(SEED)
    rows = []
    for c in controllers:
        flight = 0
        for y in ys:
            for x in xs:
                k = int(round(n * fraction(x, y)))
                for s in range(n):
                    value = metric(x, y, s) if metric else rng.lognormal(-3.0, 0.5)
                    rows.append(
                        {
                            "controller": c,
                            "flight": flight,
                            "seed": s,
                            "delay.input": x,
                            "sensors.noise_scale": y,
                            "status": "stable" if s < k else bad,
                            "diverged": s >= k and bad == "unstable",
                            "rms_phi": value,
                            "rms_z": 2 * value,
                            "t_fail": np.inf,
                        }
                    )
                    flight += 1
    return pd.DataFrame(rows)


def figure_texts(fig) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_xlabel(), ax.get_ylabel(), ax.get_title()]
        out += [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels() + ax.texts]
        if ax.get_legend():
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    for leg in fig.legends:
        out += [t.get_text() for t in leg.get_texts()]
    return out


def meshes(fig) -> list[np.ndarray]:
    return [
        np.ma.filled(c.get_array().astype(float), np.nan)
        for ax in fig.axes
        for c in ax.collections
        if isinstance(c, QuadMesh)
    ]


def contour_vertices(fig) -> list[np.ndarray]:
    sets = [c for ax in fig.axes for c in ax.collections if isinstance(c, ContourSet)]
    return [np.concatenate([p.vertices for p in cs.get_paths() if len(p.vertices)]) for cs in sets]


# --------------------------------------------------------------------------------------------
# Synthetic tables: known answers


XS = np.round(np.linspace(0.0, 1.0, 11), 10)
YS = np.round(np.linspace(0.0, 1.0, 11), 10)


def test_contour_lies_on_the_analytic_50_percent_boundary():
    # Linear in x + y inside the ramp: the stable fraction is 0.5 exactly on x + y = 1, and the
    # contour's linear interpolation between cell centres is then exact.
    table = synthetic(lambda x, y: np.clip(0.5 + (1.0 - x - y), 0.0, 1.0), XS, YS)
    fig = plots.stability_map(table, "delay.input", "sensors.noise_scale").figure
    verts = contour_vertices(fig)
    assert len(verts) == 2  # one per controller panel
    for v in verts:
        assert len(v) >= 10
        np.testing.assert_allclose(v[:, 0] + v[:, 1], 1.0, atol=1e-9)
        assert v[:, 0].min() < 0.05 and v[:, 0].max() > 0.95  # it crosses the whole map


def test_contour_of_a_sharp_boundary_is_within_half_a_cell():
    c = 0.83  # stable iff x + y < c: 0 or 1 per cell, the contour runs between the cells
    table = synthetic(lambda x, y: float(x + y < c), XS, YS, n=4)
    sm = plots.stability_map(table, "delay.input", "sensors.noise_scale", controllers=["pid"])
    fig = sm.figure
    (v,) = contour_vertices(fig)
    assert np.all(np.abs(v[:, 0] + v[:, 1] - c) <= 0.1 + 1e-9)
    grid = sm.fractions["pid"]
    expect = np.array([[float(x + y < c) for x in XS] for y in YS])
    np.testing.assert_array_equal(grid.to_numpy(), expect)
    # Unstable cells dominate above the boundary: they are hatched, and the legend says so.
    assert (sm.dominant["pid"].to_numpy() == np.where(expect == 1, "stable", "unstable")).all()
    hatched = [p for p in fig.axes[0].patches if p.get_hatch()]
    assert len(hatched) == int((expect == 0).sum())
    assert "more than half unstable" in figure_texts(fig)


def test_no_contour_when_nothing_crosses_one_half():
    table = synthetic(lambda x, y: 1.0, XS[:3], YS[:3], n=2)
    assert contour_vertices(plots.stability_map(table, "delay.input", "sensors.noise_scale").figure) == []


def test_marginal_cells_are_hatched_as_marginal():
    table = synthetic(lambda x, y: 0.2, XS[:2], YS[:2], n=5, controllers=("pid",), bad="marginal")
    sm = plots.stability_map(table, "delay.input", "sensors.noise_scale")
    assert (sm.dominant["pid"].to_numpy() == "marginal").all()
    assert {p.get_hatch() for p in sm.figure.axes[0].patches} == {HATCHES["marginal"]}
    np.testing.assert_allclose(sm.fractions["pid"].to_numpy(), 0.2)


def test_labels_units_and_shared_colour_scale():
    table = synthetic(lambda x, y: np.clip(1.2 - x - y, 0, 1), XS[:4], YS[:4], n=5)
    sm = plots.stability_map(table, "delay.input", "sensors.noise_scale")
    fig = sm.figure
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == 2
    for ax in panels:
        assert ax.get_xlabel() == "input delay [s]"
    assert panels[0].get_ylabel() == "sensor noise [x datasheet sigma]"
    cb = sm.colorbar
    assert cb.ax.get_ylabel() == "fraction of seeds stable"
    assert (cb.vmin, cb.vmax) == (0.0, 1.0)
    for m in fig.axes[0].collections:
        if isinstance(m, QuadMesh):
            assert m.norm.vmin == 0.0 and m.norm.vmax == 1.0
    assert plots.label("rms_phi") == "RMS roll error [rad]"
    assert plots.label("no.such.path") == "no.such.path"


def test_log_spaced_axis_is_drawn_in_log_coordinates():
    ys = [0.1, 1.0, 10.0]
    table = synthetic(lambda x, y: float(y < 5), XS[:3], ys, n=2, controllers=("pid",))
    ax = plots.stability_map(table, "delay.input", "sensors.noise_scale").figure.axes[0]
    np.testing.assert_allclose(ax.get_yticks(), [-1.0, 0.0, 1.0])
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0.1", "1", "10"]


def test_controller_as_a_categorical_axis():
    table = synthetic(lambda x, y: 1.0, XS[:3], [1.0], n=2, controllers=("pid", "mfsmc_state"))
    table.loc[(table.controller == "mfsmc_state") & (table["delay.input"] > 0.15), "status"] = "unstable"
    for x, y in (("delay.input", "controller"), ("controller", "delay.input")):
        sm = plots.stability_map(table, x, y)
        (grid,) = sm.fractions.values()
        g = grid if y == "controller" else grid.T
        assert list(g.index) == ["pid", "mfsmc_state"]
        np.testing.assert_array_equal(g.to_numpy(), [[1, 1, 1], [1, 1, 0]])
        axis = sm.figure.axes[0].yaxis if y == "controller" else sm.figure.axes[0].xaxis
        labels = [t.get_text() for t in axis.get_ticklabels()]
        assert labels == ["pid", "mfsmc_state"]
    only = plots.stability_map(table, "delay.input", "controller", controllers=["mfsmc_state"])
    assert list(only.fractions["all"].index) == ["mfsmc_state"]


def test_random_axis_is_binned():
    rng = np.random.default_rng(SEED)
    n = 400
    mass = rng.uniform(0.8, 1.2, n)
    table = pd.DataFrame(
        {
            "controller": "pid",
            "flight": np.arange(n),
            "seed": 0,
            "plant.mass_scale": mass,
            "delay.input": np.repeat([0.0, 0.01], n // 2),
            "status": np.where(mass < 1.0, "stable", "unstable"),
            "rms_phi": 0.1,
        }
    )
    grid = plots.stability_fraction(table, "plant.mass_scale", "delay.input", bins=4)
    np.testing.assert_allclose(grid.columns, [0.85, 0.95, 1.05, 1.15], atol=0.01)
    np.testing.assert_array_equal(grid.to_numpy(), [[1, 1, 0, 0], [1, 1, 0, 0]])
    fig = plots.stability_map(table, "plant.mass_scale", "delay.input", bins=4).figure
    assert fig.axes[0].get_xlabel() == "true / nominal mass [-] (binned)"


def test_rms_map_statistics_over_the_stable_seeds():
    table = synthetic(
        lambda x, y: 0.6, XS[:3], YS[:2], n=10, metric=lambda x, y, s: (1 + x + 10 * y) * (s + 1) * 1e-3
    )
    stable = table[table.status == "stable"]
    for stat, fn in (("median", np.median), ("p95", lambda v: np.percentile(v, 95))):
        rm = plots.rms_map(table, "delay.input", "sensors.noise_scale", "rms_phi", stat)
        for law in ("pid", "mfsmc_state"):
            rows = stable[stable.controller == law]
            cell = lambda x, y: rows[(rows["delay.input"] == x) & (rows["sensors.noise_scale"] == y)]  # noqa: E731
            expect = np.array([[fn(cell(x, y).rms_phi) for x in XS[:3]] for y in YS[:2]])
            np.testing.assert_allclose(rm.grids[law].to_numpy(), expect, rtol=1e-12)
        assert rm.colorbar.ax.get_ylabel() == f"{stat} of RMS roll error [rad]"
        np.testing.assert_allclose(meshes(rm.figure)[0], rm.grids["pid"].to_numpy())


def test_rms_map_leaves_cells_without_stable_flights_empty():
    table = synthetic(lambda x, y: float(x < 0.05), XS[:3], YS[:1], n=2, controllers=("pid",))
    grid = plots.rms_map(table, "delay.input", "sensors.noise_scale").grids["pid"]
    assert np.isfinite(grid.iloc[0, 0]) and grid.iloc[0, 1:].isna().all()


@pytest.mark.parametrize("kind", ["violin", "ecdf"])
def test_distribution_counts_the_excluded_flights(kind):
    table = synthetic(lambda x, y: 0.7, XS[:2], YS[:2], n=10, bad="marginal")
    table.loc[table.controller == "pid", "status"] = "stable"  # pid: 0 excluded; mfsmc: 3 per cell
    dist = plots.rms_distribution(table, "rms_phi", kind=kind, statuses=("stable",))
    assert dist.included == {"pid": 40, "mfsmc_state": 28}
    assert dist.excluded == {"pid": 0, "mfsmc_state": 12}
    fig = dist.figure
    text = "\n".join(figure_texts(fig))
    assert "12 of 80 flights excluded" in text
    assert ("(12 excluded)" if kind == "violin" else "mfsmc_state: n = 28, 12 excluded") in text
    assert "RMS roll error [rad]" in text
    if kind == "ecdf":  # each ECDF reaches 1 over exactly the included flights
        lines = [ln for ln in fig.axes[0].lines if len(ln.get_xdata())]
        assert len(lines) == 2


def test_distributions_and_maps_default_to_the_flights_that_did_not_diverge():
    """The package's one RMS population (analysis.stability.rms_population): marginal and
    non-diverged unstable flights count, diverged ones do not, and the note says which."""
    table = synthetic(lambda x, y: 0.7, XS[:2], YS[:1], n=10, bad="marginal")
    table.loc[(table.controller == "pid") & (table.seed == 9), ["status", "diverged"]] = ["unstable", True]
    table.loc[(table.controller == "pid") & (table.seed == 8), "status"] = "unstable"  # not diverged
    dist = plots.rms_distribution(table, "rms_phi")
    assert dist.included == {"pid": 18, "mfsmc_state": 20} and dist.excluded == {"pid": 2, "mfsmc_state": 0}
    assert "2 of 40 flights excluded (diverged)" in "\n".join(figure_texts(dist.figure))
    rm = plots.rms_map(table, "delay.input", "sensors.noise_scale", "rms_phi", "max")
    keep = table[(table.controller == "pid") & ~table.diverged & (table["delay.input"] == XS[0])]
    assert rm.grids["pid"].iloc[0, 0] == keep.rms_phi.max()


def test_distribution_by_a_numeric_axis():
    table = synthetic(lambda x, y: 1.0, XS[:3], YS[:1], n=4, controllers=("pid",))
    dist = plots.rms_distribution(table, "rms_z", by="delay.input")
    assert list(dist.included) == [0.0, 0.1, 0.2]
    assert dist.figure.axes[0].get_xlabel() == "input delay [s]"


def test_status_bars_fractions():
    table = synthetic(lambda x, y: 0.25, XS[:2], YS[:1], n=4, controllers=("pid",))
    bars = plots.status_bars(table)
    np.testing.assert_allclose(bars.fractions.loc["pid"].to_numpy(), [0.25, 0.0, 0.75])


@pytest.mark.parametrize(
    "call, key",
    [
        (lambda t: plots.stability_map(t, "delay.inpt", "sensors.noise_scale"), "x 'delay.inpt'"),
        (lambda t: plots.stability_map(t, "delay.input", "nope"), "y 'nope'"),
        (lambda t: plots.rms_map(t, "delay.input", "sensors.noise_scale", "rms_roll"), "metric 'rms_roll'"),
        (lambda t: plots.rms_map(t, "delay.input", "sensors.noise_scale", "rms_phi", "p99"), "stat 'p99'"),
        (lambda t: plots.rms_distribution(t, "rms_foo"), "metric 'rms_foo'"),
        (lambda t: plots.rms_distribution(t, "rms_phi", by="lam"), "by 'lam'"),
        (lambda t: plots.rms_distribution(t, "rms_phi", kind="box"), "kind 'box'"),
        (lambda t: plots.stability_map(t, "delay.input", "sensors.noise_scale", ["smc"]), "controller 'smc'"),
    ],
)
def test_missing_axis_or_metric_is_a_clear_error(call, key):
    table = synthetic(lambda x, y: 1.0, XS[:2], YS[:2], n=2)
    with pytest.raises(ConfigError) as e:
        call(table)
    msg = str(e.value)
    assert msg.startswith(key) and "allowed:" in msg and "\n" not in msg
    if "'delay.inpt'" in key or "'nope'" in key:
        assert "delay.input" in msg and "sensors.noise_scale" in msg and "controller" in msg
    if "metric" in key:
        assert "rms_phi" in msg and "rms_z" in msg


# --------------------------------------------------------------------------------------------
# A tiny real sweep and the plot command


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    (d / "tiny.toml").write_text(TINY)
    sw = sweep.load_sweep(d / "tiny.toml")
    out = d / "results"
    sweep.run_sweep(sw, out, progress=False, source=d / "tiny.toml")
    return out


def test_heat_map_equals_the_stable_fraction_of_the_table(tiny):
    table = load_results(tiny)
    assert len(table) == 12
    # Independently: count stable seeds per grid point by a plain loop over the rows.
    xs, ys = [0.0, 0.005], [0.5, 1.0, 2.0]
    count = np.zeros((3, 2))
    total = np.zeros((3, 2))
    for x, y, status in zip(table["delay.input"], table["sensors.noise_scale"], table["status"]):
        i, j = ys.index(y), xs.index(x)
        total[i, j] += 1
        count[i, j] += status == "stable"
    sm = plots.stability_map(table, "delay.input", "sensors.noise_scale")
    np.testing.assert_allclose(sm.fractions["pid"].to_numpy(), count / total)
    np.testing.assert_allclose(meshes(sm.figure)[0], count / total)
    np.testing.assert_allclose(
        plots.stability_fraction(table, "delay.input", "sensors.noise_scale"), count / total
    )


def test_plot_command_writes_the_figures(tiny, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MFSMC_JAX_CACHE", "off")
    with reviewing(monkeypatch) as seen:  # every figure the command writes: tests/figure_review.py
        rc = cli.main(
            [
                "plot",
                str(tiny),
                "--metric",
                "rms_phi",
                "--format",
                "png",
                "svg",
                "--flights",
                "pid:0",
                "pid:11",
            ]
        )
    printed = capsys.readouterr()
    assert rc == 0, printed.err
    assert len(seen) == 12 and not {f: p for f, p in seen if p}
    median = (tiny / "figures" / "rms_phi_median_delay-input_sensors-noise_scale.svg").read_text()
    assert "median RMS roll error [rad] per cell" in median  # the title names the metric
    for toml in ("flight-pid-0.toml", "flight-pid-11.toml"):  # each re-flown row as a scenario
        assert "[noise]" in (tiny / "figures" / toml).read_text()
    figs = tiny / "figures"
    stem = "stability_delay-input_sensors-noise_scale"
    # 2 seeds per cell: a 95th percentile of 2 flights is their maximum, so no p95 map, and a note
    assert not list(figs.glob("rms_phi_p95_*")) and "no p95 maps" in printed.out
    for name in (
        stem,
        "status",
        "rms_phi_median_delay-input_sensors-noise_scale",
        "rms_phi_violin",
        "rms_phi_ecdf",
        "flights_pid-0_pid-11",
    ):
        png, svg = figs / f"{name}.png", figs / f"{name}.svg"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert b"<svg" in svg.read_bytes()[:2000], name
    svg = (figs / f"{stem}.svg").read_text()
    assert "input delay [s]" in svg and "fraction of seeds stable" in svg
    assert not list(figs.glob("*.pdf"))
    page = (tiny / "index.html").read_text()  # one page for the folder, linking every png written
    for png in figs.glob("*.png"):
        assert f'src="figures/{png.name}"' in page, png.name


def test_flight_figure_of_re_flown_sweep_flights(tiny):
    traces = trace_sweep_flights(tiny, [("pid", 3), "pid:4"], trace_every=4)  # the CLI test's kernel
    series = plots.flight_figure(traces, title=f"re-simulated flights of {tiny.name}")
    labels = list(series.traces)
    assert labels[0].startswith("pid #3 (") and labels[1].startswith("pid #4 (")
    table = load_results(tiny)
    assert f"delay.input={table.loc[3, 'delay.input']:.3g}" in labels[0]
    trace = series.traces[labels[0]]
    assert len(trace) == 50 and {"t", "z", "z_est", "z_ref", "phi", "phi_est"} <= set(trace.columns)
    with pytest.raises(ConfigError, match="flight 12"):
        trace_sweep_flights(tiny, [("pid", 12)])


@pytest.mark.parametrize(
    "argv, part",
    [
        (
            ["--x", "delay.inpt"],
            "--x 'delay.inpt': not an axis column of the results; "
            "allowed: controller, seed, delay.input, sensors.noise_scale",
        ),
        (["--x", "delay.input", "--y", "delay.input"], "--y 'delay.input': must differ from --x"),
        (["--metric", "rms_roll"], "--metric 'rms_roll': not a metric column"),
        (["--controller", "smc"], "--controller 'smc': not a controller of this sweep; allowed: pid"),
        (["--flights", "pid-3"], "--flights 'pid-3': allowed: LAW:ID"),
        (["--flights", "pid:99"], "--flights 'pid:99': no flight 99 of pid; allowed: 0..11"),
        (["--format", "jpg"], "--format 'jpg': not a figure format; allowed: png, pdf, svg"),
    ],
)
def test_plot_command_mistakes_exit_2(tiny, argv, part, capsys):
    assert cli.main(["plot", str(tiny), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and part in err and err.count("\n") == 1


def test_plot_command_on_a_folder_without_results(tmp_path, capsys):
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "no results.parquet" in capsys.readouterr().err


def _synthetic_dir(path, grid: list[str]) -> None:
    table = synthetic(lambda x, y: np.clip(1.2 - x - y, 0, 1), XS[:3], YS[:2], n=3)
    path.mkdir()
    table.to_parquet(path / "results.parquet", index=False)
    manifest = {"config": {"sweep": {"grid": {a: [] for a in grid}}}}
    (path / "manifest.json").write_text(json.dumps(manifest))


@pytest.mark.parametrize(
    "grid, x, stem",
    [
        (["delay.input", "sensors.noise_scale"], [], "stability_delay-input_sensors-noise_scale"),
        (["sensors.noise_scale", "delay.input"], [], "stability_sensors-noise_scale_delay-input"),
        (["delay.input"], [], "stability_delay-input_controller"),
        ([], ["--x", "sensors.noise_scale"], "stability_sensors-noise_scale_controller"),
        ([], [], None),
    ],
)
def test_plot_command_picks_the_grid_axes(tmp_path, grid, x, stem, capsys):
    _synthetic_dir(tmp_path / "r", grid)
    assert cli.main(["plot", str(tmp_path / "r"), "--metric", "rms_z", "--format", "png", *x]) == 0
    names = sorted(p.name for p in (tmp_path / "r" / "figures").iterdir())
    assert "status.png" in names and "rms_z_violin.png" in names and "rms_z_ecdf.png" in names
    stability = [n for n in names if n.startswith("stability_")]
    assert stability == ([f"{stem}.png"] if stem else [])
    capsys.readouterr()


def test_stability_map_draws_the_attitude_boundary_and_marks_the_stand_in():
    """A table with the linear analysis: the attitude rate's zero contour is drawn dashed (the
    checked column, not the maximum over channels), the altitude stand-in's dotted and labelled
    as the stand-in; per cell the fraction of seeds whose linear loop decays is kept, the rule of
    margin --linear (a cell with rates -0.1, -0.1, +1 is on the stable side, its mean is not)."""
    delays, lams = np.linspace(0.1, 0.3, 5), [0.5, 1.0, 2.0]
    rows = [
        {
            "controller": "mfsmc_state",
            "delay.input": d,
            "mfsmc.lam": lam,
            "seed": s,
            "status": "stable" if d < 0.2 else "unstable",
            "lin_growth_att": d - 0.19,
            "lin_growth_z": 0.24 - d,
            "lin_growth": max(d - 0.19, 0.24 - d),  # > 0 everywhere
        }
        for d in delays
        for lam in lams
        for s in range(2)
    ]
    table = pd.DataFrame(rows)
    sm = plots.stability_map(table, "delay.input", "mfsmc.lam")
    lin, lin_z = sm.linear["mfsmc_state"], sm.linear_z["mfsmc_state"]
    assert lin.shape == (3, 5) and (lin.iloc[0] > 0.5).sum() == 2  # lin_growth_att, not lin_growth
    assert (lin_z.iloc[0] > 0.5).sum() == 2 and np.all(lin_z.iloc[0].to_numpy()[-2:] == 1.0)
    cell = (table["delay.input"] == delays[-1]) & (table["mfsmc.lam"] == 0.5)
    extra = table[cell].iloc[:1].assign(seed=2, lin_growth_att=-0.1)
    table.loc[cell, "lin_growth_att"] = [-0.1, 1.0]
    both = pd.concat([table, extra], ignore_index=True)
    odd = plots.stability_map(both, "delay.input", "mfsmc.lam").linear["mfsmc_state"]
    assert odd.iloc[0, -1] == pytest.approx(2 / 3)
    legend = {
        t.get_text(): h for leg in sm.figure.legends for t, h in zip(leg.get_texts(), leg.legend_handles)
    }
    att = "attitude linear boundary (lin_growth_att = 0)"
    z = "altitude: describing-function stand-in (lin_growth_z = 0)"
    assert att in legend and z in legend
    assert legend[att].get_linestyle() == "--" and legend[z].get_linestyle() == ":"


def test_stability_map_classes_and_wilson_intervals():
    """The map's classes follow the one rule and its interval bounds are the Wilson interval of
    each cell's stable fraction, counted here from the statuses (scipy's Wilson interval)."""
    from scipy.stats import binomtest

    cells = {  # (x, y) -> statuses of its seeds
        (0.0, 0.0): ["stable"] * 4 + ["marginal"] * 3 + ["unstable"] * 3,  # plurality stable: mixed
        (1.0, 0.0): ["stable"] * 6 + ["unstable"] * 4,
        (0.0, 1.0): ["stable"] * 3 + ["unstable"] * 7,
        (1.0, 1.0): ["stable"] * 5 + ["marginal"] * 5,  # an even split: mixed
    }
    rows = [
        {"controller": "pid", "a": x, "b": y, "seed": i, "status": st}
        for (x, y), sts in cells.items()
        for i, st in enumerate(sts)
    ]
    sm = plots.stability_map(pd.DataFrame(rows), "a", "b")
    want = {(0.0, 0.0): "mixed", (1.0, 0.0): "stable", (0.0, 1.0): "unstable", (1.0, 1.0): "mixed"}
    for (x, y), sts in cells.items():
        assert sm.dominant["pid"].loc[y, x] == want[(x, y)]
        ref = binomtest(sts.count("stable"), len(sts)).proportion_ci(method="wilson")
        assert sm.lo["pid"].loc[y, x] == pytest.approx(ref.low, abs=1e-12)
        assert sm.hi["pid"].loc[y, x] == pytest.approx(ref.high, abs=1e-12)
    labels = {t.get_text() for leg in sm.figure.legends for t in leg.get_texts()}
    assert {"mixed (no class over half)", "more than half unstable"} <= labels


# --------------------------------------------------------------------------------------------
# The estimate's failures figure


@pytest.mark.parametrize("n_failed, weighted", [(6, True), (200, True), (200, False)])
def test_failures_figure_says_weighted_its_sample_size_and_too_few(n_failed, weighted):
    """The diagonal's red histogram is the importance-weighted density (numpy's weighted
    histogram of the same bins), on a y scale; the title says "weighted" and Kish's effective
    sample size (sum w)^2 / sum w^2, or "unweighted" and the count; under 10 it says too few."""
    from mfsmc_jax.config.sweep import Axis
    from mfsmc_jax.plotting.estimate import failures_figure

    axes = [
        Axis("plant.mass_scale", "random", dist="uniform", args=(0.8, 1.2), lo=0.8, hi=1.2),
        Axis("delay.input", "random", dist="uniform", args=(0.0, 0.02), lo=0.0, hi=0.02),
    ]
    rng = np.random.default_rng(SEED)
    n = 1000
    flights = pd.DataFrame(
        {"plant.mass_scale": rng.uniform(0.8, 1.2, n), "delay.input": rng.uniform(0, 0.02, n)}
    )
    flights["failed"] = False
    flights.loc[flights["delay.input"].nlargest(n_failed).index, "failed"] = True
    flights["weight"] = np.exp(rng.normal(0.0, 1.0, n)) if weighted else 1.0
    fig = failures_figure(flights, axes, "t")
    bad = flights[flights["failed"]]
    w = bad["weight"].to_numpy()
    ess = w.sum() ** 2 / (w**2).sum()
    assert fig.failed == n_failed and fig.weighted == weighted and fig.ess == pytest.approx(ess)
    if not weighted:
        assert fig.ess == pytest.approx(n_failed)
    ax = fig.figure.axes[0]  # the first diagonal panel: plant.mass_scale
    step = ax.patches[-1]  # the red step histogram, drawn last
    xy = step.get_xy()
    bins = np.unique(xy[:, 0])  # the step's corners: the bin edges it drew
    assert len(bins) == 31 and bins[0] <= 0.8 + 1e-3 and bins[-1] >= 1.2 - 1e-3
    expected, _ = np.histogram(bad["plant.mass_scale"], bins=bins, weights=w, density=True)
    drawn = xy[:, 1]
    assert all(np.isclose(drawn, h, rtol=1e-9, atol=0).any() for h in expected)  # every bin's height
    assert drawn.max() == pytest.approx(expected.max(), rel=1e-9)
    assert len(ax.get_yticks()) > 1 and ax.get_ylabel() == "density"
    text = fig.figure.get_suptitle()
    assert text.startswith("t\n") and f"{n_failed} failing flights" in text
    assert ("importance-weighted, effective sample size " + f"{ess:.1f}" in text) == weighted
    assert ("unweighted" in text) != weighted
    assert ("fewer than 10 effective failures" in text) == (ess < 10)
