"""The README's promises: its Python code runs as written, and its commands name real options."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")


def python_blocks(text: str) -> list[str]:
    """The fenced ```python blocks of a Markdown text, in order."""
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.S | re.M)


def test_readme_has_a_python_section():
    blocks = python_blocks(README)
    assert blocks, "README.md has no ```python block"
    code = "\n".join(blocks)
    for name in ("load_scenario", "simulate_jit", "load_sweep", "run_sweep", "load_results", "stability_map"):
        assert name in code


@pytest.mark.slow
def test_readme_python_runs_as_written(tmp_path, monkeypatch, capsys):
    """Every ```python block, executed in order from a copy of the repository root's layout."""
    (tmp_path / "sweeps").symlink_to(REPO / "sweeps")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MFSMC_JAX_CACHE", "off")
    namespace: dict = {"__name__": "__readme__"}
    for block in python_blocks(README):
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the README's own code
    printed = capsys.readouterr().out
    assert "RMS roll error [rad]:" in printed
    table = namespace["table"]
    assert len(table) == namespace["sweep"].n_flights == 2 * 4 * 5  # 2 seeds x 4 delays x 5 noise levels
    assert (tmp_path / "out" / "python_sweep" / "stability.png").is_file()
    assert namespace["sm"].fractions["pid"].shape == (5, 4)


@pytest.mark.parametrize(
    "command", ["simulate", "sweep", "plot", "margin", "report", "tune", "falsify", "estimate", "sensitivity"]
)
def test_readme_commands_use_options_that_exist(command, capsys):
    """Every ``--option`` the README shows after ``mfsmc-jax <command>`` is one its parser knows."""
    from mfsmc_jax.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._subparsers._group_actions if a.dest == "command").choices[command]
    known = {o for a in sub._actions for o in a.option_strings}
    used = set()
    for line in README.splitlines():
        for part in re.split(r"[;&|]", line):
            m = re.search(rf"mfsmc-jax {command}\b(.*)", part)
            if m:
                used |= set(re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", m.group(1)))
    assert used, f"the README shows no mfsmc-jax {command} command"
    assert used <= known, f"unknown options for {command}: {sorted(used - known)}"
