"""Every notebook in notebooks/ executes, in small mode, and writes its figures.

The notebooks are jupytext percent-format ``.py`` files (``# %%`` cells), so each runs as a plain
script in a fresh interpreter: no Jupyter needed. ``MFSMC_NOTEBOOK_SMALL=1`` shrinks their sweeps
to a few short flights of one or two laws; their outputs go to a temporary folder, result folders
they would read are pointed at folders that do not exist (so each runs its own small sweep), and
the compilation cache is one temporary folder shared by the three runs.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # compiles several big kernels (see pyproject's markers)

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.py"))

# Figures each notebook must have written (under <out>/<notebook>-small/).
EXPECTED = {
    "quickstart": ["figures/stability.png", "figures/rms_phi_median.png", "results.parquet"],
    "exploration": [
        "figures/rms_phi_violin.png",
        "figures/rms_z_ecdf.png",
        "figures/worst_flight.png",
        "results/results.parquet",
    ],
    "reliability": [
        "figures/failures.png",
        "figures/convergence.png",
        "figures/sobol.png",
        "estimate/estimate.json",
        "sensitivity/sobol.parquet",
    ],
    "paper_study": [
        "figures/lambda_delay_stability.png",
        "figures/mfsmc_pair_rms_z_ecdf.png",
        "figures/pid_vs_mfsmc_status.png",
        "figures/pid_vs_mfsmc_rms_phi_violin.png",
        "lambda-delay/results.parquet",
        "mfsmc_pair/results.parquet",
        "pid_vs_mfsmc/results.parquet",
        "pid_offset-trajectory/results.parquet",
    ],
}


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("jax_cache")


def test_every_notebook_is_tested():
    assert {p.stem for p in NOTEBOOKS} == set(EXPECTED)
    for p in NOTEBOOKS:
        head = p.read_text(encoding="utf-8")
        assert "format_name: percent" in head and "# %%" in head, p.name
    assert not list((REPO / "notebooks").glob("*.ipynb")), "commit the .py (jupytext) files only"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_in_small_mode(path, tmp_path, cache):
    out = tmp_path / "out"
    env = {
        **os.environ,
        "MFSMC_NOTEBOOK_SMALL": "1",
        "MFSMC_NOTEBOOK_OUT": str(out),
        "MFSMC_RESULTS": str(tmp_path / "no_results"),
        "MFSMC_ESTIMATE": str(tmp_path / "no_results"),
        "MFSMC_SENSITIVITY": str(tmp_path / "no_results"),
        "MFSMC_PAPER_RESULTS": str(tmp_path / "no_results"),
        "MFSMC_JAX_CACHE": str(cache),
        "MPLBACKEND": "Agg",
    }
    proc = subprocess.run(
        [sys.executable, str(path)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    folder = out / f"{path.stem}-small"
    for name in EXPECTED[path.stem]:
        assert (folder / name).is_file() and (folder / name).stat().st_size > 0, name


def test_notebooks_read_the_folders_the_readme_writes():
    """The exploration notebook's default results folder is the one the README's set-up command
    writes, and the quickstart names the same folder (no re-run of the quick sweep)."""
    import re

    readme = (REPO / "README.md").read_text(encoding="utf-8")
    setup = next(line for line in readme.splitlines() if "pip install -e" in line and "sweep" in line)
    folder = re.search(r"sweep sweeps/quick\.toml --out (\S+)", setup).group(1)
    exploration = (REPO / "notebooks" / "exploration.py").read_text(encoding="utf-8")
    default = re.search(r'"MFSMC_RESULTS", ROOT((?: / "[^"]+")+)\)', exploration).group(1)
    assert "/".join(re.findall(r'"([^"]+)"', default)) == folder
    assert f"--out {folder}" in (REPO / "notebooks" / "quickstart.py").read_text(encoding="utf-8")
