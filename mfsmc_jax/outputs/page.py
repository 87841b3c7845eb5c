"""One HTML page per results folder: ``DIR/index.html``, what a person opens to read a sweep.

The page is one file with inline CSS and script (no network) written beside ``DIR/results.parquet``;
the figures stay in ``DIR/figures/``, linked relatively, so the folder can be moved, zipped or
served as it is (the page alone shows no figures). It holds, in order:

1. the title (the sweep's name, when the manifest or config names it, and the folder name) and
   the comment block at the top of ``DIR/sweep.toml`` as a description, when there is one;
2. the sweep: its grid axes with their values, its random axes with their distributions (from
   ``manifest["config"]["sweep"]``), the scenario settings and overrides, and the counts
   (controllers, flights per controller, seeds, grid points, flights, how many diverged);
3. the summary, one row per controller (:func:`summary_table`), units in the headers, in two tables
   that fit 1200 px: the outcome (status shares, divergence, t_fail), the errors (RMS median, p95);
4. every figure with its title and caption, the png inline, a link to the pdf beside it;
5. the provenance: the key facts (package and JAX versions, device, date, command line, config
   path, git commit, config hash, timings: what the manifest holds), the manifest in ``<details>``.

Everything that comes from data (names, values, manifest strings) is HTML-escaped. An inline
script marks every image that failed to load with a visible "figure missing: NAME" note and sets
``data-images-broken``, ``data-images-loaded`` and ``data-tables-wide`` on ``<body>`` (what a
headless-browser test reads). No JAX nor matplotlib here: writing the page takes milliseconds.
"""

from __future__ import annotations

import html
import json
import math
import os
import re
import shlex
import urllib.parse
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import pandas as pd

from mfsmc_jax.analysis.stability import STATUSES, classify, rms_population, wilson
from mfsmc_jax.names import DOF_UNIT, DOFS, METRIC_FAMILY, metric_label
from mfsmc_jax.plotting.maps import HATCH_LABELS, HATCHES


@dataclass(frozen=True)
class FigureEntry:
    """One figure of the page.

    Attributes:
        path: the figure file (png); the link is computed relative to the page's folder, and a
            pdf of the same name beside it gets a link too.
        title: short heading.
        caption: what the figure shows, in one or two sentences, for a person who opens the page.
    """

    path: Path
    title: str
    caption: str


# --------------------------------------------------------------------------------------------
# Summary table

NO_VALUE = "-"  # what a cell shows when there is nothing to show (no failure, no finite value)


def _p95(values: pd.Series) -> float:
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return float(np.percentile(v, 95)) if len(v) else math.nan


def _median(values: pd.Series) -> float:
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else math.nan


def _statuses(table: pd.DataFrame) -> pd.Series | None:
    """The status of each flight: the ``status`` column, else classified from the metrics (an old
    table), else None (a table without the columns to tell)."""
    if "status" in table:
        return cast(pd.Series, table["status"]).astype(object)
    if "diverged" in table and all(f"osc_{d}" in table for d in DOFS):
        return classify(table).astype(object)
    return None


def _controllers(table: pd.DataFrame) -> list[str]:
    if "controller" not in table:
        raise ValueError(f"results table has no 'controller' column; it has: {', '.join(table.columns)}")
    return [str(c) for c in pd.unique(cast(pd.Series, table["controller"]))]


def summary_table(table: pd.DataFrame) -> pd.DataFrame:
    """One row per controller (index ``controller``, in the order of the table), with columns:

    * ``flights``: number of flights;
    * ``<status> [%]`` for each status of :data:`mfsmc_jax.analysis.stability.STATUSES` (and any other
      status the table holds), the share of the controller's flights, and ``stable 95% CI [%]``,
      the Wilson interval of the stable share (:func:`mfsmc_jax.analysis.stability.wilson`), as
      text ``"lo-hi"``;
    * ``diverged [%]``: share of flights that hit a divergence limit (when ``diverged`` exists);
    * ``RMS over``: the flights the RMS statistics cover, the package's one RMS population
      (:func:`mfsmc_jax.analysis.stability.rms_population`: the flights that did not diverge), as
      text ``"310 of 320 flights (not diverged; 10 diverged)"``;
    * ``rms_<dof> median [unit]`` and ``rms_<dof> p95 [unit]`` for each ``rms_<dof>`` column
      present, over those flights (finite values);
    * ``t_fail median [s]``: the median time of failure of the flights that failed (finite
      ``t_fail``), ``"-"`` when none did (never ``inf``).

    Shares and statistics are floats (NaN where nothing is finite); the ``t_fail`` column holds
    floats or ``"-"``.
    """
    laws = _controllers(table)
    statuses = _statuses(table)
    shown = list(STATUSES)
    if statuses is not None:  # a status outside the vocabulary still gets its column, after the rest
        shown += [str(s) for s in pd.unique(statuses) if s not in STATUSES]
    rms = [d for d in DOFS if f"rms_{d}" in table]
    rows = []
    for law in laws:
        mask = (table["controller"].astype(str) == law).to_numpy()
        part = cast(pd.DataFrame, table[mask])
        n = len(part)
        row: dict[str, Any] = {"controller": law, "flights": n}
        if statuses is not None:
            st = statuses[mask]
            for s in shown:
                row[f"{s} [%]"] = 100.0 * float((st == s).sum()) / n if n else math.nan
            lo, hi = wilson(int((st == "stable").sum()), n)
            row["stable 95% CI [%]"] = f"{100 * lo:.1f}-{100 * hi:.1f}" if n else NO_VALUE
        if "diverged" in part:
            row["diverged [%]"] = (
                100.0 * float(cast(pd.Series, part["diverged"]).astype(bool).sum()) / n if n else math.nan
            )
        pop = rms_population(part)
        row["RMS over"] = pop.text
        for d in rms:
            unit = DOF_UNIT[d]
            values = cast(pd.Series, cast(pd.Series, part[f"rms_{d}"])[pop.mask])
            row[f"rms_{d} median [{unit}]"] = _median(values)
            row[f"rms_{d} p95 [{unit}]"] = _p95(values)
        if "t_fail" in part:
            t = cast(pd.Series, part["t_fail"]).to_numpy(dtype=float)
            failed = t[np.isfinite(t)]
            row["t_fail median [s]"] = float(np.median(failed)) if len(failed) else NO_VALUE
        rows.append(row)
    columns = ["controller", "flights"]
    if statuses is not None:
        columns += [f"{s} [%]" for s in shown]
        columns.insert(columns.index("stable [%]") + 1, "stable 95% CI [%]")
    if "diverged" in table:
        columns.append("diverged [%]")
    columns.append("RMS over")
    columns += [f"rms_{d} {stat} [{DOF_UNIT[d]}]" for d in rms for stat in ("median", "p95")]
    if "t_fail" in table:
        columns.append("t_fail median [s]")
    out = pd.DataFrame(rows, columns=columns).set_index("controller")
    if "t_fail median [s]" in out:
        out["t_fail median [s]"] = out["t_fail median [s]"].astype(object)
    return out


# --------------------------------------------------------------------------------------------
# Text helpers


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _num(value: Any, digits: int = 3) -> str:
    """A number for a person: ``digits`` significant digits; ``"-"`` for NaN or inf."""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.{digits}g}" if math.isfinite(value) else NO_VALUE
    return str(value)


def _cell(column: str, value: Any) -> str:
    """A summary-table cell: shares with one decimal, statistics with 3 significant digits."""
    if isinstance(value, (float, np.floating)) and column.endswith("[%]"):
        return f"{float(value):.1f}" if math.isfinite(value) else NO_VALUE
    return _num(value)


def _href(path: Path, page_dir: Path) -> str:
    """The URL of ``path`` relative to the page's folder (percent-encoded; a file URI when there
    is no relative path, e.g. another drive on Windows)."""
    target = Path(path).resolve()
    try:
        rel = os.path.relpath(target, Path(page_dir).resolve())
    except ValueError:
        return target.as_uri()
    return urllib.parse.quote(Path(rel).as_posix())


def _metric_label(metric: str) -> str:
    """``RMS roll error [rad]`` for ``rms_phi`` and the other tracking-error metrics
    (:func:`mfsmc_jax.names.metric_label`); the name itself otherwise."""
    family = METRIC_FAMILY.get(metric)
    return metric_label(metric) if family is not None and family.group == "error" else metric


def _table(header: Sequence[str], rows: Iterable[Sequence[str]], cls: str = "") -> str:
    """An HTML table; ``header`` and ``rows`` are already-escaped HTML fragments."""
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "\n".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    attr = f' class="{cls}"' if cls else ""
    return f"<table{attr}>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"


# --------------------------------------------------------------------------------------------
# Sweep description


def _mapping(value: Any) -> Mapping[str, Any]:
    """``value`` when it is a mapping (a table of the manifest or its config), else an empty one."""
    return value if isinstance(value, Mapping) else {}


def _sweep_config(manifest: Mapping[str, Any]) -> Mapping[str, Any]:
    config = manifest.get("config")
    sweep = config.get("sweep") if isinstance(config, Mapping) else None
    return sweep if isinstance(sweep, Mapping) else {}


def _sweep_name(manifest: Mapping[str, Any]) -> str | None:
    """The sweep's name: ``name`` in the manifest, its config or ``[sweep]``, else the stem of the
    config file the manifest names; None when nothing names it."""
    config = _mapping(manifest.get("config"))
    for source in (manifest, config, _sweep_config(manifest)):
        name = source.get("name")
        if isinstance(name, str) and name.strip():
            return name.strip()
    for key in ("config_path", "config_file", "sweep_file", "source"):
        value = manifest.get(key)
        if isinstance(value, str) and value.strip():
            return Path(value).stem
    return None


def _description(folder: Path) -> str | None:
    """The comment block at the top of ``DIR/sweep.toml`` (the sweep's own words), if any."""
    path = Path(folder) / "sweep.toml"
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    words = []
    for line in lines:
        if not line.startswith("#"):
            break
        words.append(line.lstrip("#").strip())
    return " ".join(w for w in words if w) or None


def _grid_values(spec: Any) -> tuple[str, list[float] | None]:
    """``(how the config gives it, the values)`` of a grid axis (values None if unreadable)."""
    if isinstance(spec, list):
        return "list", [float(v) for v in spec if isinstance(v, (int, float))]
    if isinstance(spec, Mapping) and len(spec) == 1:
        ((kind, args),) = spec.items()
        if kind in ("linspace", "logspace") and isinstance(args, list) and len(args) == 3:
            a, b, n = float(args[0]), float(args[1]), int(args[2])
            values = np.linspace(a, b, n) if kind == "linspace" else np.logspace(a, b, n)
            return f"{kind}({_num(a)}, {_num(b)}, {n})", [float(v) for v in values]
    return json.dumps(spec), None


def _random_text(spec: Any) -> str:
    """``uniform(0.8, 1.2)``, ``normal(mean 0.25, std 0.02), clipped to [0.15, 0.35]`` ..."""
    if not isinstance(spec, Mapping):
        return json.dumps(spec)
    words = []
    for dist, names in (
        ("uniform", ("", "")),
        ("normal", ("mean ", "std ")),
        ("lognormal", ("mu ", "sigma ")),
    ):
        args = spec.get(dist)
        if isinstance(args, list) and len(args) == 2:
            text = f"{dist}({names[0]}{_num(args[0])}, {names[1]}{_num(args[1])})"
            words.append(text + (" = exp(N(mu, sigma))" if dist == "lognormal" else ""))
    if not words:
        return json.dumps(spec)
    lo, hi = spec.get("min"), spec.get("max")
    if lo is not None or hi is not None:
        words.append(
            f"clipped to [{_num(lo) if lo is not None else '-inf'}, {_num(hi) if hi is not None else 'inf'}]"
        )
    return ", ".join(words)


def _observed(values: pd.Series) -> str:
    """What the table holds of an axis the config does not describe: its values or range."""
    v = cast(pd.Series, pd.to_numeric(values, errors="coerce")).to_numpy(dtype=float)
    v = np.unique(v[np.isfinite(v)])
    if len(v) == 0:
        return NO_VALUE
    if len(v) <= 12:
        return ", ".join(_num(x) for x in v)
    return f"{len(v)} values in [{_num(v[0])}, {_num(v[-1])}]"


def _axes_section(table: pd.DataFrame, manifest: Mapping[str, Any]) -> str:
    sweep = _sweep_config(manifest)
    grid = _mapping(sweep.get("grid"))
    rand = _mapping(sweep.get("random"))
    rows = []
    for path, spec in grid.items():
        how, values = _grid_values(spec)
        shown = ", ".join(_num(v) for v in values) if values is not None else NO_VALUE
        n = str(len(values)) if values is not None else NO_VALUE
        how_text = "" if how == "list" else f" <em>({_esc(how)})</em>"  # linspace(...) / logspace(...)
        rows.append([_esc(path), "grid", n, _esc(shown) + how_text])
    for path, spec in rand.items():
        rows.append([_esc(path), "random", "per flight", _esc(_random_text(spec))])
    # Axes the table or the manifest names but the config does not (an old or hand-made table).
    named = manifest.get("axes")
    if not isinstance(named, list):
        named = []
    dotted = [c for c in table.columns if "." in str(c)]
    for path in dict.fromkeys([*map(str, named), *dotted]):
        if path not in grid and path not in rand and path in table:
            rows.append(
                [_esc(path), "from the table", NO_VALUE, _esc(_observed(cast(pd.Series, table[path])))]
            )
    if not rows:
        return "<p>No sweep axes: every flight of a controller flies the same scenario.</p>"
    return _table(["axis", "kind", "levels", "values / distribution"], rows, "axes")


def _counts_section(table: pd.DataFrame, manifest: Mapping[str, Any]) -> str:
    sweep = _sweep_config(manifest)
    laws = _controllers(table)
    per_law = cast(
        pd.Series, table.groupby(cast(pd.Series, table["controller"]).astype(str), sort=False).size()
    )
    sizes = sorted({int(n) for n in per_law})
    per_text = (
        str(sizes[0])
        if len(sizes) == 1
        else ", ".join(f"{law} {int(cast(int, per_law[law]))}" for law in laws)
    )
    if isinstance(sweep.get("seeds"), int):
        seeds = str(sweep["seeds"])
    else:
        seeds = str(table["seed"].nunique()) if "seed" in table else NO_VALUE
    if isinstance(sweep.get("seed"), int):
        seeds += f" (master seed {sweep['seed']})"
    grid = _mapping(sweep.get("grid"))
    levels = [_grid_values(spec)[1] for spec in grid.values()]
    points = (
        str(int(np.prod([len(v) for v in levels if v is not None])))
        if levels and None not in levels
        else NO_VALUE
    )
    total = f"{len(table)}"
    planned = manifest.get("n_flights")
    if isinstance(planned, int) and planned != len(table):
        total += f" (of {planned} planned: the sweep is unfinished)"
    items = [
        ("controllers", f"{len(laws)}: {', '.join(laws)}"),
        ("flights per controller", per_text),
        ("seeds per grid point", seeds),
        ("grid points", points),
        ("flights", total),
    ]
    if "diverged" in table:
        n_div = int(cast(pd.Series, table["diverged"]).astype(bool).sum())
        share = f" ({100.0 * n_div / len(table):.1f} %)" if len(table) else ""
        items.append(("diverged", f"{n_div}{share}"))
    statuses = _statuses(table)
    if statuses is not None:
        counts = statuses.value_counts()
        order = list(STATUSES) + [s for s in counts.index if s not in STATUSES]
        items.append(("by status", ", ".join(f"{s} {int(cast(int, counts.get(s, 0)))}" for s in order)))
    config = _mapping(manifest.get("config"))
    scenario = config.get("scenario")
    if isinstance(scenario, Mapping) and scenario:
        items.append(("scenario", "; ".join(f"{k} = {json.dumps(v)}" for k, v in scenario.items())))
    overrides = manifest.get("overrides")
    if isinstance(overrides, list) and overrides:
        items.append(("overrides", "; ".join(map(str, overrides))))
    items.append(("plant kinematics", _kinematics(scenario, overrides)))
    rows = "\n".join(f"<tr><th>{_esc(k)}</th><td>{_esc(v)}</td></tr>" for k, v in items)
    return f'<table class="keys">\n{rows}\n</table>'


def _kinematics(scenario: Any, overrides: Any) -> str:
    """The plant model the flights flew (``SimConfig.kinematics``): the last ``--set`` of it, else
    the scenario's, else the default (the paper's)."""
    labels = {"euler_rates": "the paper's model: Euler rates as body rates", "rigid_body": "exact"}
    value = (scenario.get("kinematics") if isinstance(scenario, Mapping) else None) or "euler_rates"
    for key, sep, raw in (str(t).partition("=") for t in (overrides if isinstance(overrides, list) else ())):
        value = raw.strip().strip("\"'") if sep and key.strip() == "kinematics" else value
    return f"{value} ({labels[value]})" if value in labels else str(value)


def _is_error_column(column: str) -> bool:
    """The summary's tracking-error columns (``RMS over`` and ``rms_<dof> <stat> [unit]``)."""
    return column == "RMS over" or column.startswith("rms_")


def _summary_section(table: pd.DataFrame) -> str:
    """The summary (:func:`summary_table`) as two tables, so that each fits a 1200 px window:
    ``summary`` (flights, status shares, divergence, t_fail) and ``errors`` (which flights the
    RMS statistics cover, and each DOF's median and p95), both one row per controller."""
    summary = summary_table(table)

    def part(columns: list[str], cls: str) -> str:
        header = ["controller"] + [_esc(c) for c in columns]
        rows = [[_esc(law)] + [_esc(_cell(c, summary.at[law, c])) for c in columns] for law in summary.index]
        return _table(header, rows, cls)

    outcome = [c for c in summary.columns if not _is_error_column(c)]
    errors = [c for c in summary.columns if _is_error_column(c)]
    note = (
        "<p class=\"note\">Shares are of each controller's flights; the stable share's 95% Wilson "
        "interval beside it; t_fail is the median time of divergence of the flights that diverged, "
        f"&ldquo;{NO_VALUE}&rdquo; when none did. Below, RMS statistics are over the flights that "
        "did not diverge (column &ldquo;RMS over&rdquo;: a diverged flight's error covers only the "
        "ticks before it diverged).</p>"
    )
    return part(outcome, "summary") + "\n" + note + "\n" + part(errors, "summary errors")


# --------------------------------------------------------------------------------------------
# Figures


def _figures_section(figures: Sequence[FigureEntry], page_dir: Path) -> str:
    if not figures:
        return "<p>No figures (run <code>mfsmc-jax plot DIR</code> to draw them).</p>"
    parts = []
    for i, fig in enumerate(figures):
        path = Path(fig.path)
        pdf = path.with_suffix(".pdf")
        link = (
            f' <a class="pdf" href="{_esc(_href(pdf, page_dir))}">pdf</a>'
            if pdf != path and pdf.is_file()
            else ""
        )
        anchor = f"fig-{i + 1}"
        parts.append(
            f'<figure id="{anchor}">\n'
            f'<h3><a href="#{anchor}">{_esc(fig.title)}</a></h3>\n'
            f'<img src="{_esc(_href(path, page_dir))}" alt="{_esc(fig.title)}" '
            f'data-name="{_esc(path.name)}" loading="eager">\n'
            f"<figcaption>{_esc(fig.caption)}{link}</figcaption>\n"
            "</figure>"
        )
    return "\n".join(parts)


def _axis_pair(rest: str, axes: Sequence[str]) -> tuple[str, str] | None:
    """The (x, y) axes whose file-name form (dots as dashes, joined by ``_``) is ``rest``."""
    for x in axes:
        for y in axes:
            if x != y and rest == f"{x.replace('.', '-')}_{y.replace('.', '-')}":
                return x, y
    return None


def _describe_figure(stem: str, axes: Sequence[str]) -> tuple[str, str]:
    """Title and caption of a figure from the file name ``mfsmc-jax plot`` gives it."""
    if stem == "status":
        return (
            "Status by controller",
            (
                "Share of each controller's flights classed stable, marginal or unstable "
                "(stacked bars; n is the number of flights)."
            ),
        )
    if stem.startswith("stability_"):
        pair = _axis_pair(stem[len("stability_") :], axes)
        x, y = pair or (stem[len("stability_") :], "")
        over = f"{x} × {y}" if pair else x
        return (
            f"Stability map: {over}",
            (
                f"Fraction of seeds classed stable in each cell of {over}, one panel per controller; "
                "the white contour is the 50 % boundary; hatched cells: "
                + ", ".join(f"{HATCH_LABELS[k]} ({h})" for k, h in HATCHES.items())
                + "; grey cells have no flight."
            ),
        )
    for kind, words in (("violin", "violins, median marked"), ("ecdf", "empirical CDF")):
        if stem.endswith(f"_{kind}"):
            metric = _metric_label(stem[: -len(kind) - 1])
            return (
                f"{metric}: {'distribution' if kind == 'violin' else 'CDF'}",
                (
                    f"Distribution of the {metric} over the flights of each controller that did not diverge "
                    f"({words}); how many flights were left out is written on the figure."
                ),
            )
    stats = {"median": "median", "p95": "95th percentile", "mean": "mean", "max": "maximum"}
    match = re.fullmatch(r"(?P<metric>.+?)_(?P<stat>median|p95|mean|max)_(?P<rest>.+)", stem)
    if match:
        pair = _axis_pair(match["rest"], axes)
        over = f"{pair[0]} × {pair[1]}" if pair else match["rest"]
        metric, stat = _metric_label(match["metric"]), stats[match["stat"]]
        return (
            f"{metric}, {stat}: {over}",
            (
                f"The {stat} over the seeds of the {metric} of the flights that did not diverge in each cell of "
                f"{over}, one panel per controller; grey cells have no such flight."
            ),
        )
    if stem.startswith("flights_"):
        which = stem[len("flights_") :].replace("_", ", ")
        return (
            "Re-simulated flights",
            (
                f"True, desired and estimated altitude, roll, pitch and yaw of the flights {which} "
                "(controller-flight id), re-simulated from the sweep."
            ),
        )
    return stem, ""


def figure_entries(
    folder: Path, manifest: Mapping[str, Any] | None = None, files: Sequence[Path] | None = None
) -> list[FigureEntry]:
    """A :class:`FigureEntry` for every png of ``files`` (default: every png in ``DIR/figures``),
    titled and captioned from the file names that ``mfsmc-jax plot`` writes (status, stability
    map, RMS maps and distributions, re-simulated flights); any other png gets its file name as
    title and no caption.

    Order: status, stability maps, then per metric its median and p95 maps, violin and CDF,
    then re-simulated flights, then the rest.
    """
    manifest = manifest or {}
    sweep = _sweep_config(manifest)
    axes = [str(a) for a in manifest.get("axes", []) or []]
    for section in ("grid", "random"):
        if isinstance(sweep.get(section), Mapping):
            axes += [str(a) for a in sweep[section] if str(a) not in axes]
    axes += ["controller", "seed"]
    files = sorted((Path(folder) / "figures").glob("*.png")) if files is None else list(files)
    kind_rank = {"median": 0, "p95": 1, "violin": 2, "ecdf": 3}

    def key(path: Path) -> tuple:
        stem = path.stem
        if stem == "status":
            return (0, "", 0, stem)
        if stem.startswith("stability_"):
            return (1, "", 0, stem)
        if stem.startswith("flights_"):
            return (3, "", 0, stem)
        match = re.fullmatch(r"(?P<metric>.+?)_(?P<kind>median|p95)_.+", stem) or re.fullmatch(
            r"(?P<metric>.+)_(?P<kind>violin|ecdf)", stem
        )
        if match:
            metric = match["metric"]
            dof = metric.rsplit("_", 1)[-1]
            return (2, f"{DOFS.index(dof) if dof in DOFS else 9}{metric}", kind_rank[match["kind"]], stem)
        return (4, "", 0, stem)

    out = []
    for path in sorted(files, key=key):
        title, caption = _describe_figure(path.stem, axes)
        out.append(FigureEntry(path=path, title=title, caption=caption))
    return out


# --------------------------------------------------------------------------------------------
# Provenance

# Manifest keys shown first, in this order, with a label; any key a manifest spells otherwise
# still appears, under "other" (a missing key is skipped).
_PROVENANCE = (
    ("package_version", "mfsmc_jax version"),
    ("jax_version", "JAX version"),
    ("device", "device"),
    ("date", "date"),
    ("created", "created"),
    ("started", "started"),
    ("finished_at", "finished at"),
    ("command", "command line"),
    ("command_line", "command line"),
    ("argv", "command line"),
    ("config_path", "config file"),
    ("config_file", "config file"),
    ("sweep_file", "config file"),
    ("source", "config file"),
    ("git_commit", "git commit"),
    ("git", "git"),
    ("commit", "git commit"),
    ("git_dirty", "git dirty"),
    ("config_hash", "config hash"),
    ("chunk_size", "chunk size"),
    ("linear", "linear analysis"),
    ("finished", "finished"),
    ("n_flights", "flights planned"),
    ("flights_done", "flights done"),
    ("flights_this_run", "flights this run"),
    ("seconds_this_run", "seconds this run"),
    ("flights_per_second_this_run", "flights per second this run"),
)
_SHOWN_ELSEWHERE = ("config", "overrides", "controllers", "axes", "counts")


def _value_text(key: str, value: Any) -> str:
    if key in ("command", "command_line", "argv") and isinstance(value, list):
        return shlex.join(map(str, value))
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=False)
    if isinstance(value, float):
        return _num(value, 6)
    return str(value)


def _versions_text(manifest: Mapping[str, Any]) -> str | None:
    """``"mfsmc-jax 0.4.0, jax 0.10.2, ..."`` from the build record's versions, if any."""
    versions = _mapping(_mapping(manifest.get("build")).get("versions"))
    return ", ".join(f"{name} {value}" for name, value in versions.items()) or None


def _provenance_section(manifest: Mapping[str, Any]) -> str:
    """A short table of the key facts (the :data:`_PROVENANCE` keys, the build's versions, any
    other key with a short scalar value); the whole manifest, records such as ``build`` and
    ``classify`` included, behind a ``<details>`` as indented JSON."""
    known = {k for k, _ in _PROVENANCE}

    def short(key: str) -> bool:
        value = manifest[key]
        if key in ("command", "command_line", "argv"):
            return True
        return not isinstance(value, (dict, list)) and len(str(value)) <= 80

    items = [(label, key) for key, label in _PROVENANCE if manifest.get(key) is not None and short(key)]
    items += [
        (key, key)
        for key, value in manifest.items()
        if key not in known and key not in _SHOWN_ELSEWHERE and value is not None and short(key)
    ]
    rows = [
        f"<tr><th>{_esc(label)}</th><td><code>{_esc(_value_text(key, manifest[key]))}</code></td></tr>"
        for label, key in items
    ]
    versions = _versions_text(manifest)
    if versions:
        rows.append(f"<tr><th>build versions</th><td><code>{_esc(versions)}</code></td></tr>")
    body = '<table class="keys">\n' + "\n".join(rows) + "\n</table>" if rows else "<p>No manifest.</p>"
    if manifest:
        record = json.dumps(manifest, indent=2, default=str)
        body += (
            "\n<details><summary>full record (<code>manifest.json</code>)</summary>\n"
            f"<pre>{_esc(record)}</pre>\n</details>"
        )
    return body


# --------------------------------------------------------------------------------------------
# The page

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2em auto;
       max-width: 1150px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 1.8em; }
h3 { font-size: 1.05em; margin: 0 0 0.4em; }
h3 a { color: inherit; text-decoration: none; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ddd; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
thead th { background: #f3f3f3; }
table.summary td { text-align: right; font-variant-numeric: tabular-nums; }
table.summary td:first-child { text-align: left; font-weight: 600; }
table.summary th { max-width: 7.5em; }  /* headers wrap: the table fits a 1200 px window */
table.keys th { background: #f7f7f7; font-weight: 600; white-space: nowrap; }
table.keys td { overflow-wrap: anywhere; }  /* a long command line wraps inside the page */
.scroll { overflow-x: auto; }
figure { margin: 1.5em 0; padding: 0.8em; border: 1px solid #e3e3e3; border-radius: 4px; }
figure img { max-width: 100%; height: auto; display: block; }
figcaption { margin-top: 0.4em; color: #444; font-size: 0.93em; }
a.pdf { margin-left: 0.5em; font-size: 0.9em; }
.missing { color: #b00; font-weight: 600; background: #fff0f0; padding: 0.5em; border: 1px dashed #b00; }
.note, .description { color: #555; font-size: 0.92em; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
code { font-size: 0.92em; }
"""

# After load (images loaded or failed), flag every image that did not load and count both kinds:
# a user sees a deleted figure, a headless-browser test reads the counts from <body>.
_SCRIPT = """
window.addEventListener("load", function () {
  var broken = 0, loaded = 0;
  document.querySelectorAll("img").forEach(function (img) {
    if (img.complete && img.naturalWidth > 0) { loaded += 1; return; }
    broken += 1;
    var note = document.createElement("p");
    note.className = "missing";
    note.textContent = "figure missing: " + (img.getAttribute("data-name") || img.getAttribute("src"));
    img.insertAdjacentElement("afterend", note);
    img.style.display = "none";
  });
  document.body.dataset.imagesBroken = String(broken);
  document.body.dataset.imagesLoaded = String(loaded);
  var wide = 0;  // tables wider than the page: they would need a sideways scroll
  document.querySelectorAll("table").forEach(function (t) {
    if (t.scrollWidth > document.body.clientWidth + 1) { wide += 1; }
  });
  document.body.dataset.tablesWide = String(wide);
});
"""


def render_index(
    folder: Path,
    table: pd.DataFrame,
    manifest: dict,
    figures: Sequence[FigureEntry],
    *,
    title: str | None = None,
    page_dir: Path | None = None,
) -> str:
    """The HTML text of the results folder's page (module docstring lists what it holds).

    Args:
        folder: the results folder (its name goes into the title; ``sweep.toml`` there gives the
            description).
        table: the results table, one row per flight.
        manifest: ``DIR/manifest.json`` as a dict (may be empty: the page then has less to say).
        figures: the figures to show, in this order.
        title: the page title (default: the sweep's name and the folder name).
        page_dir: the folder the page will be written to, which figure links are relative to
            (default ``folder``).
    """
    folder = Path(folder)
    page_dir = Path(page_dir) if page_dir is not None else folder
    manifest = manifest or {}
    if title is None:
        name = _sweep_name(manifest)
        title = f"{name} — {folder.name}" if name and name != folder.name else (folder.name or str(folder))
    description = _description(folder)
    desc = f'<p class="description">{_esc(description)}</p>\n' if description else ""
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_esc(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<h1>{_esc(title)}</h1>
{desc}<p class="note">Results folder <code>{_esc(folder.name)}</code>: one row per flight in
<code>results.parquet</code>, figures in <code>figures/</code>.</p>

<h2 id="sweep">Sweep</h2>
{_axes_section(table, manifest)}
{_counts_section(table, manifest)}

<h2 id="summary">Summary by controller</h2>
<div class="scroll">
{_summary_section(table)}
</div>

<h2 id="figures">Figures</h2>
{_figures_section(figures, page_dir)}

<h2 id="provenance">Provenance</h2>
{_provenance_section(manifest)}

<script>{_SCRIPT}</script>
</body>
</html>
"""


def write_index(
    folder: Path,
    table: pd.DataFrame,
    manifest: dict,
    figures: Sequence[FigureEntry],
    *,
    out: Path | None = None,
    title: str | None = None,
) -> Path:
    """Write the page (:func:`render_index`) to ``out`` (default ``DIR/index.html``), figure links
    relative to its folder; returns its path."""
    folder = Path(folder)
    out = Path(out) if out is not None else folder / "index.html"
    text = render_index(folder, table, manifest, figures, title=title, page_dir=out.parent)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return out


__all__ = ["FigureEntry", "figure_entries", "render_index", "summary_table", "write_index"]
