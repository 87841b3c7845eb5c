"""The results folder's page (mfsmc_jax.outputs.page): what it links, counts and escapes.

A synthetic sweep (three laws, a 2 x 2 grid and one random axis, three seeds, statuses with
diverged flights) and tiny real png files. Without a browser the page is parsed with the
standard library's HTMLParser: every image resolves to a file, the summary table matches counts
made here from the table, units are in the headers, data is escaped, nothing is fetched from
the network. With a headless Chromium (skipped when none is installed; CI installs Debian's, and
there a skip fails the run) the page is loaded for real: its script must count every image as
loaded and no table wider than a 1200 px window, and a deleted figure as broken; a screenshot
must show something.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
import urllib.parse
import zlib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest

from mfsmc_jax.analysis.stability import STATUSES
from mfsmc_jax.outputs import page

SEED = 20180112
NASTY = 'law<&>"x"'  # a controller name that must come out escaped
LAWS = ("pid", "mfsmc_state", NASTY)
GRID = {"delay.input": [0.0, 0.01], "sensors.noise_scale": [1.0, 2.0]}
SEEDS = 3
FIGURES = ("status", "stability_delay-input_sensors-noise_scale", "rms_phi_violin")
COMMAND = "mfsmc-jax sweep sweeps/a<b&c.toml --out out/x"


# --------------------------------------------------------------------------------------------
# Fixtures: a synthetic results folder


def write_png(path: Path, width: int = 24, height: int = 16, seed: int = 0) -> None:
    """A valid RGB png (a colour gradient), written with zlib alone."""
    y, x = np.mgrid[0:height, 0:width]
    rgb = np.stack([x * 255 // width, y * 255 // height, np.full_like(x, 40 * seed % 255)], axis=-1)
    raw = b"".join(b"\x00" + row.astype(np.uint8).tobytes() for row in rgb)  # filter 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8 bit, truecolour
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


def synthetic_table() -> pd.DataFrame:
    """One row per flight: 4 grid points x 3 seeds per law, statuses drawn at random (the PID
    never diverges, so its t_fail column must read "-"); the last law loses one flight, so the
    flight counts differ."""
    rng = np.random.default_rng(SEED)
    points = [(d, s) for d in GRID["delay.input"] for s in GRID["sensors.noise_scale"]]
    rows = []
    for law in LAWS:
        for i in range(len(points) * SEEDS):
            d, s = points[i // SEEDS]
            status = "stable" if law == "pid" else str(rng.choice(STATUSES))
            diverged = status == "unstable" and i % 2 == 0
            rows.append(
                {
                    "controller": law,
                    "flight": i,
                    "seed": i % SEEDS,
                    "delay.input": d,
                    "sensors.noise_scale": s,
                    "plant.mass_scale": float(rng.uniform(0.8, 1.2)),
                    "rms_z": float(rng.uniform(0.01, 0.2)),
                    "rms_phi": float(rng.uniform(0.001, 0.05)),
                    "rms_theta": float(rng.uniform(0.001, 0.05)),
                    "rms_psi": float(rng.uniform(0.001, 0.05)),
                    "status": status,
                    "diverged": diverged,
                    "t_fail": float(rng.uniform(1.0, 9.0)) if diverged else np.inf,
                }
            )
    table = pd.DataFrame(rows)
    return table.drop(index=table.index[-1]).reset_index(drop=True)


def synthetic_manifest() -> dict:
    return {
        "config": {
            "scenario": {"duration": 10.0},
            "sweep": {
                "controllers": list(LAWS),
                "seeds": SEEDS,
                "seed": 0,
                "grid": GRID,
                "random": {"plant.mass_scale": {"uniform": [0.8, 1.2]}},
            },
        },
        "controllers": list(LAWS),
        "axes": [*GRID, "plant.mass_scale"],
        "package_version": "9.9.9",
        "jax_version": "0.0.1",
        "command": COMMAND,
        "git_commit": "0123abc",
    }


@pytest.fixture
def results(tmp_path) -> tuple[Path, pd.DataFrame, dict, list[page.FigureEntry]]:
    """A results folder with figures (png, and a pdf beside the first), not yet a page."""
    folder = tmp_path / "my sweep"  # a space: the links must be percent-encoded
    figs = folder / "figures"
    figs.mkdir(parents=True)
    for i, name in enumerate(FIGURES):
        write_png(figs / f"{name}.png", seed=i)
    (figs / f"{FIGURES[0]}.pdf").write_bytes(b"%PDF-1.4\n%%EOF\n")
    entries = [
        page.FigureEntry(figs / f"{name}.png", f"title {name} <&>", f"caption of {name} & co")
        for name in FIGURES
    ]
    return folder, synthetic_table(), synthetic_manifest(), entries


class Page(HTMLParser):
    """What the tests read of a page: attributes of img/a/script/link, the tables' cells."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.imgs: list[dict] = []
        self.links: list[str] = []
        self.resources: list[str] = []  # src/href of anything that would be fetched
        self.tables: list[tuple[str, list[list[str]]]] = []  # (class, rows of cell texts, header first)
        self.body: dict = {}
        self._table: str | None = None
        self._cell: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        if tag == "a" and "href" in a:
            self.links.append(a["href"])
        if tag in ("img", "script", "link", "iframe", "source", "video", "audio", "embed"):
            self.resources += [a[k] for k in ("src", "href") if a.get(k)]
        if tag == "body":
            self.body = a
        if tag == "table":
            self._table = a.get("class", "")
            self.tables.append((self._table, []))
        if tag == "tr" and self._table is not None:
            self.tables[-1][1].append([])
        if tag in ("td", "th") and self._table is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][1][-1].append("".join(self._cell).strip())
            self._cell = None
        if tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)

    def table(self, cls: str) -> list[list[str]]:
        """The rows of the first table of class ``cls``."""
        return next(rows for c, rows in self.tables if c == cls)

    def pairs(self) -> str:
        """Every row of every table as "a = b = c", joined by " | " (for substring checks)."""
        return " | ".join(" = ".join(r) for _, rows in self.tables for r in rows)


def resolve(page_path: Path, url: str) -> Path:
    return page_path.parent / urllib.parse.unquote(url)


# --------------------------------------------------------------------------------------------
# Without a browser


def test_page_links_counts_and_escapes(results):
    folder, table, manifest, entries = results
    out = page.write_index(folder, table, manifest, entries)
    assert out == folder / "index.html"
    text = out.read_text(encoding="utf-8")
    doc = Page(text)

    # Every figure is there, linked relatively, and the link resolves; the pdf beside the first too.
    assert len(doc.imgs) == len(FIGURES)
    for img, name in zip(doc.imgs, FIGURES):
        assert img["src"] == f"figures/{name}.png"
        assert resolve(out, img["src"]).is_file()
    pdfs = [h for h in doc.links if h.endswith(".pdf")]
    assert pdfs == [f"figures/{FIGURES[0]}.pdf"] and resolve(out, pdfs[0]).is_file()

    # Self-contained: nothing fetched from elsewhere, no network address at all.
    assert all(not re.match(r"[a-z]+:", r) for r in doc.resources), doc.resources
    assert "http://" not in text and "https://" not in text
    assert "data-images-broken" not in text.split("<script>")[0]  # only the script sets it

    # Summary: one row per law, flight counts and status shares counted here, units in the headers.
    # Two tables, one row per law each: the outcome, then the tracking errors.
    outcome, errors = doc.table("summary"), doc.table("summary errors")
    assert [r[0] for r in outcome[1:]] == [r[0] for r in errors[1:]] == list(LAWS)
    for h in ("t_fail median [s]", "stable [%]", "diverged [%]"):
        assert h in outcome[0] and h not in errors[0], outcome[0]
    for h in ("rms_z median [m]", "rms_z p95 [m]", "rms_phi median [rad]", "rms_psi p95 [rad]", "RMS over"):
        assert h in errors[0] and h not in outcome[0], errors[0]
    header = outcome[0] + errors[0][1:]
    rows = [a + b[1:] for a, b in zip(outcome[1:], errors[1:])]
    col = {h: i for i, h in enumerate(header)}
    for row in rows:
        law = table[table["controller"] == row[0]]
        assert int(row[col["flights"]]) == len(law)
        for s in STATUSES:
            assert float(row[col[f"{s} [%]"]]) == pytest.approx(100 * (law["status"] == s).mean(), abs=0.05)
        assert float(row[col["diverged [%]"]]) == pytest.approx(100 * law["diverged"].mean(), abs=0.05)
    assert int(rows[1][col["flights"]]) != int(rows[2][col["flights"]])  # the dropped flight shows
    assert rows[0][col["t_fail median [s]"]] == "-"  # PID never failed
    assert all("inf" not in cell.lower() and "nan" not in cell.lower() for r in rows for cell in r)
    for row in rows:  # each row says which flights its RMS covers, and how many diverged
        law = table[table["controller"] == row[0]]
        n_div = int(law["diverged"].sum())
        assert (
            row[col["RMS over"]]
            == f"{len(law) - n_div} of {len(law)} flights (not diverged; {n_div} diverged)"
        )
    assert "RMS statistics are over the flights that did not diverge" in text

    # Escaping: raw text never holds the data's markup; the parsed text holds it intact.
    for raw in (NASTY, COMMAND, "title status <&>"):
        assert raw not in text
    assert "law&lt;&amp;&gt;&quot;x&quot;" in text

    # The sweep: grid axes with their values, the random axis with its distribution, the counts.
    axes = {r[0]: r for r in doc.table("axes")[1:]}
    assert axes["delay.input"][1:] == ["grid", "2", "0, 0.01"]
    assert axes["sensors.noise_scale"][3] == "1, 2"
    assert axes["plant.mass_scale"][1] == "random" and "uniform(0.8, 1.2)" in axes["plant.mass_scale"][3]
    flat = doc.pairs()
    assert f"flights = {len(table)}" in flat
    assert f"diverged = {int(table['diverged'].sum())} " in flat
    assert "grid points = 4" in flat and f"seeds per grid point = {SEEDS}" in flat
    # Provenance: what the manifest holds, nothing invented.
    assert "mfsmc_jax version = 9.9.9" in flat and "git commit = 0123abc" in flat
    assert f"command line = {COMMAND}" in flat and "device" not in flat


def test_summary_table_values():
    table = synthetic_table()
    summary = page.summary_table(table)
    assert list(summary.index) == list(LAWS)
    for law in LAWS:
        rows = table[table["controller"] == law]
        failed = rows.loc[np.isfinite(rows["t_fail"]), "t_fail"]
        expected = np.median(failed) if len(failed) else "-"
        assert summary.at[law, "t_fail median [s]"] == (pytest.approx(expected) if len(failed) else "-")
        kept = rows[~rows["diverged"].astype(bool)]  # the RMS population: flights not diverged
        n_div = len(rows) - len(kept)
        assert summary.at[law, "rms_theta p95 [rad]"] == pytest.approx(np.percentile(kept["rms_theta"], 95))
        assert summary.at[law, "rms_z median [m]"] == pytest.approx(np.median(kept["rms_z"]))
        assert (
            summary.at[law, "RMS over"]
            == f"{len(kept)} of {len(rows)} flights (not diverged; {n_div} diverged)"
        )
        shares = sum(summary.at[law, f"{s} [%]"] for s in STATUSES)
        assert shares == pytest.approx(100.0)
        k = int((rows["status"] == "stable").sum())
        ref = binomtest(k, len(rows)).proportion_ci(method="wilson")
        assert summary.at[law, "stable 95% CI [%]"] == f"{100 * ref.low:.1f}-{100 * ref.high:.1f}"
    assert (table.groupby("controller")["diverged"].sum() > 0).any()  # some law has a left-out flight


def test_provenance_is_a_short_table_with_the_full_record_behind_details(results):
    """The build record (versions and the resolved values, a wall of JSON) is not a table row:
    its versions are one short row, the record itself is in the ``<details>``."""
    folder, table, manifest, entries = results
    resolved = {f"plant.p{i}": 0.1 * i for i in range(60)}
    manifest = {
        **manifest,
        "build": {"versions": {"mfsmc-jax": "9.9.9", "jax": "0.0.1"}, "resolved": resolved},
    }
    text = page.render_index(folder, table, manifest, entries)
    keys = Page(text).tables[-1]
    assert keys[0] == "keys"
    cells = {r[0]: r[1] for r in keys[1]}
    assert cells["build versions"] == "mfsmc-jax 9.9.9, jax 0.0.1" and "build" not in cells
    assert all(len(c) <= 80 and "{" not in c for c in cells.values()), cells
    details = text[text.index("<details>") : text.index("</details>")]
    assert (
        "&quot;plant.p59&quot;: 5.9" in details and "&quot;git_commit&quot;: &quot;0123abc&quot;" in details
    )


def test_page_without_manifest_or_figures(tmp_path):
    """An empty manifest and no figures: a page all the same, named after the folder."""
    table = synthetic_table().drop(columns=["t_fail", "rms_psi"])
    text = page.render_index(tmp_path / "bare", table, {}, [])
    doc = Page(text)
    assert "<title>bare</title>" in text and doc.imgs == []
    header = doc.table("summary")[0] + doc.table("summary errors")[0]
    assert "rms_psi median [rad]" not in header and "t_fail median [s]" not in header
    # The axes come from the table when the config does not describe them.
    assert {r[0] for r in doc.table("axes")[1:]} == {"delay.input", "sensors.noise_scale", "plant.mass_scale"}


def test_figure_entries_from_plot_file_names(tmp_path):
    figs = tmp_path / "figures"
    figs.mkdir()
    names = [
        "rms_phi_ecdf",
        "rms_z_violin",
        "rms_phi_median_delay-input_sensors-noise_scale",
        "status",
        "stability_delay-input_sensors-noise_scale",
        "zzz_custom",
    ]
    for n in names:
        write_png(figs / f"{n}.png")
    entries = page.figure_entries(tmp_path, synthetic_manifest())
    assert [e.path.stem for e in entries] == [
        "status",
        "stability_delay-input_sensors-noise_scale",
        "rms_z_violin",
        "rms_phi_median_delay-input_sensors-noise_scale",
        "rms_phi_ecdf",
        "zzz_custom",
    ]
    titles = {e.path.stem: e.title for e in entries}
    stability = "Stability map: delay.input × sensors.noise_scale"
    assert titles["stability_delay-input_sensors-noise_scale"] == stability
    assert titles["rms_phi_median_delay-input_sensors-noise_scale"].startswith("RMS roll error [rad], median")
    assert all(e.caption for e in entries if e.path.stem != "zzz_custom")


# --------------------------------------------------------------------------------------------
# With a headless browser


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


CHROMIUM = _chromium()
needs_browser = pytest.mark.skipif(
    CHROMIUM is None,
    reason="no headless browser installed (chromium, chromium-browser or google-chrome not on PATH)",
)


def run_chromium(tmp_path: Path, url: str, *extra: str) -> subprocess.CompletedProcess:
    profile = tmp_path / f"profile-{len(list(tmp_path.glob('profile-*')))}"  # one per call: no lock
    command = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=5000",
        *extra,
        url,
    ]
    done = subprocess.run(command, check=False, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def body_counts(dom: str) -> tuple[int, int]:
    body = re.search(r"<body[^>]*>", dom)
    assert body, dom[:2000]
    broken = re.search(r'data-images-broken="(\d+)"', body.group(0))
    loaded = re.search(r'data-images-loaded="(\d+)"', body.group(0))
    assert broken and loaded, f"the page's script did not run: {body.group(0)}"
    return int(broken.group(1)), int(loaded.group(1))


@needs_browser
def test_browser_loads_every_figure(results, tmp_path):
    folder, table, manifest, entries = results
    out = page.write_index(folder, table, manifest, entries)
    dom = run_chromium(tmp_path, out.as_uri(), "--dump-dom", "--window-size=1200,2000").stdout
    assert body_counts(dom) == (0, len(FIGURES))
    assert 'class="missing"' not in dom  # no note added (the script itself holds the words)
    assert 'data-tables-wide="0"' in dom  # the summary table fits a 1200 px window

    shot = tmp_path / "page.png"
    run_chromium(tmp_path, out.as_uri(), f"--screenshot={shot}", "--window-size=1200,2000")
    assert shot.is_file() and shot.stat().st_size > 10_000
    from matplotlib.image import imread

    pixels = imread(shot)
    assert pixels.shape[:2] == (2000, 1200)
    assert len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 10  # text, tables, figures


@needs_browser
def test_browser_marks_a_missing_figure(results, tmp_path):
    folder, table, manifest, entries = results
    out = page.write_index(folder, table, manifest, entries)
    (folder / "figures" / f"{FIGURES[1]}.png").unlink()
    dom = run_chromium(tmp_path, out.as_uri(), "--dump-dom").stdout
    assert body_counts(dom) == (1, len(FIGURES) - 1)
    assert f'<p class="missing">figure missing: {FIGURES[1]}.png</p>' in dom
