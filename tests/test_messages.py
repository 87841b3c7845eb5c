"""What a user reads: help texts, the messages for a wrong file, a malformed --set value, an
unfinished folder, missing report inputs, the progress lines and the one-flight table. In-process
and before anything compiles."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mfsmc_jax import cli
from mfsmc_jax.engine.sweep import Progress

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("command", ["simulate", "sweep", "plot", "report", "margin", "tune", "falsify"])
def test_help_has_no_doubled_percent(command, capsys):
    assert cli.main([command, "--help"]) == 0
    assert "%%" not in capsys.readouterr().out


@pytest.fixture
def backend_up(monkeypatch):
    """The commands run in this process, whose JAX backend may be up already with its own device
    count (another test of the worker): choosing the device count is left out."""
    from mfsmc_jax.engine import parallel

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)


@pytest.mark.parametrize(
    "argv, part",
    [
        (
            ["sweep", "sweeps/falsify_pid_delay.toml", "--dry-run"],
            "this is a falsify config ([falsify] table",
        ),
        (["sweep", "sweeps/tune_pid_roll.toml", "--dry-run"], "this is a tune config"),
        (["sweep", "sweeps/margins.toml", "--dry-run"], "a margin search, `mfsmc-jax margin FILE"),
        (["sweep", "missing.toml", "--dry-run"], "missing.toml: sweep config not found"),
        (["simulate", "--set", "trajectory.z.steps.0.amp=[0.3"], "the value [0.3 is malformed TOML"),
        (["simulate", "--set", "trajectory.z.steps.0.amp=abc"], "allowed: a finite number\n"),
    ],
)
def test_messages_name_the_file_kind_and_the_command(argv, part, capsys, monkeypatch, backend_up):
    monkeypatch.chdir(ROOT)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.splitlines()) == 1
    assert part.replace("([falsify] table", "(it has a [falsify] table") in err
    assert "[-inf, inf)" not in err


def test_falsify_given_a_tune_config_names_tune(capsys, monkeypatch, tmp_path, backend_up):
    monkeypatch.chdir(ROOT)
    argv = ["falsify", "sweeps/tune_pid_roll.toml", "--controller", "pid", "--out", str(tmp_path / "f")]
    assert cli.main(argv) == 2
    assert "this is a tune config" in capsys.readouterr().err


def _unfinished(folder: Path, done: int, total: int) -> Path:
    """A sweep folder as a Ctrl-C leaves it: manifest and ``done`` flights' chunk files."""
    (folder / "chunks" / "pid").mkdir(parents=True)
    (folder / "manifest.json").write_text(
        json.dumps({"n_flights": total, "chunk_size": 40, "finished": False})
    )
    for a in range(0, done, 40):
        (folder / "chunks" / "pid" / f"{a:09d}-{a + 40:09d}.parquet").write_bytes(b"")
    return folder


@pytest.mark.parametrize("command", ["plot", "report"])
def test_an_unfinished_sweep_says_how_far_and_how_to_finish(command, tmp_path, capsys):
    folder = _unfinished(tmp_path / "quick", 200, 480)
    assert cli.main([command, str(folder)]) == 2
    err = capsys.readouterr().err
    assert "an unfinished sweep (200 of 480 flights saved)" in err
    assert f"mfsmc-jax sweep --resume --out {folder}" in err


def test_missing_report_inputs_come_with_their_commands():
    from mfsmc_jax.report import claims
    from mfsmc_jax.report.runs import missing_command

    dirs = [ROOT / "sweeps" / "paper", ROOT / "sweeps" / "paper" / "tune"]
    sweep_cmd = missing_command(claims.ROLES["pid_offset:trajectory"], dirs)
    assert sweep_cmd.startswith("mfsmc-jax sweep ") and "pid_offset-trajectory.toml" in sweep_cmd
    assert "--out out/paper/pid_offset-trajectory" in sweep_cmd
    tune_cmd = missing_command(claims.ROLES["pid_vs_mfsmc:tune-mfsmc_state"], dirs)
    assert tune_cmd.startswith("mfsmc-jax tune ") and "tune/pid_vs_mfsmc.toml" in tune_cmd
    assert "--controller mfsmc_state --out out/paper/pid_vs_mfsmc-tune-mfsmc_state" in tune_cmd
    assert "CONFIG.toml" not in sweep_cmd + tune_cmd
    readme = (ROOT / "README.md").read_text()
    tour = readme[readme.index("A tour") : readme.index("## Python")]
    assert "mfsmc-jax tune sweeps/paper/tune/pid_vs_mfsmc.toml" in tour  # the tour makes them


def test_more_devices_than_cores_is_warned():
    """Two JAX devices on one core: the device count is set before JAX starts, as the CLI does
    (``parallel.use_cpu_devices``), so in a fresh process (a second or two, nothing compiles)."""
    code = (
        "import argparse, os\n"
        "from mfsmc_jax.engine import parallel\n"
        "from mfsmc_jax.cli.options import local_devices\n"
        "parallel.use_cpu_devices(2)\n"
        "os.cpu_count = lambda: 1\n"
        "print(local_devices(argparse.Namespace(devices=2)))\n"
    )
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["2"]
    assert "warning: --devices 2 on 1 CPU core(s)" in done.stderr


class _Log(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


@pytest.mark.parametrize("tty", [True, False])
def test_progress_lines_leave_no_blank_line(tty, monkeypatch):
    """Two laws, two chunks each: the engine's pause-log-pause-log around each compile."""
    out = _Log(tty)
    monkeypatch.setattr("sys.stderr", out)
    bar = Progress(8)
    for law in ("pid", "mfsmc_state"):
        bar.pause()
        print(f"compiling the {law} kernel", file=out)
        bar.pause()
        print(f"compiled the {law} kernel", file=out)
        bar.update(2, law)
        bar.update(2, law)
    bar.close()
    lines = [ln.split("\r")[-1] for ln in out.getvalue().split("\n")]
    assert "" not in lines[:-1], out.getvalue()  # only the text's end
    assert ("\r" in out.getvalue()) == tty
    assert sum("flights/s" in ln for ln in lines) == (2 if tty else 4)


def test_one_flight_table_gives_every_row_its_unit():
    from mfsmc_jax.names import METRIC_NAMES

    labels = {
        fields[0].rsplit("_", 1)[0]: label
        for _, rows in cli.metric_rows(list(METRIC_NAMES))
        for label, fields in rows
    }
    assert labels["t_limit"].endswith("[s]") and labels["growth"].endswith("[1/s]")
    assert labels["tail_frac"].endswith("[-]") and labels["osc"].endswith("[per s]")
    assert labels["rms"] == "RMS error (true)"  # the header gives its units
    assert all(len(label) < cli.LABEL_WIDTH for label in labels.values())


# Issue 34's message defects: each names the key, what is allowed and, for a typo, the near name.
ESTIMATE_CONFIG = """
[scenario]
duration = 0.5
[sweep]
[sweep.random]
"plant.mass_scale" = { uniform = [0.95, 1.05] }
"""


def test_an_unknown_table_of_an_estimate_config_lists_estimate_and_the_near_name(tmp_path, capsys):
    config = tmp_path / "e.toml"
    config.write_text(ESTIMATE_CONFIG + "[estimates]\nbudget = 10\n")
    assert cli.main(["estimate", str(config), "--controller", "pid", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1
    assert "unknown key 'estimates' at the top level (did you mean 'estimate'?)" in err
    assert err.rstrip().endswith("allowed: scenario, sweep, estimate")
    assert not (tmp_path / "o").exists()


def test_the_cli_budget_check_agrees_with_the_config(tmp_path, capsys):
    """``--budget B`` is refused by the command line exactly when ``[estimate] budget = B`` is by
    the config (both ``>= 2``): no value passes one and fails the other."""
    from mfsmc_jax.config import ConfigError
    from mfsmc_jax.config.estimate import estimate_from_table
    from mfsmc_jax.config.scenario import read_toml

    config = tmp_path / "e.toml"
    config.write_text(ESTIMATE_CONFIG)
    raw = read_toml(config)
    for budget in (0, 1, 2, 3):
        try:
            estimate_from_table(raw, "pid", budget=budget)
            config_ok = True
        except ConfigError:
            config_ok = False
        code = cli.main(["estimate", str(config), "--controller", "pid", "--budget", str(budget), "--help"])
        err = capsys.readouterr().err
        assert (code == 0) == config_ok == (budget >= 2), (budget, err)
        if not config_ok:
            assert f"argument --budget: '{budget}': allowed: an integer >= 2" in err


def test_a_typo_in_a_distribution_names_the_key_and_the_near_one(tmp_path, capsys, backend_up):
    config = tmp_path / "s.toml"
    config.write_text(ESTIMATE_CONFIG.replace("uniform = [0.95, 1.05]", "normal = [1.0, 0.05], mn = 0.5"))
    assert cli.main(["sweep", str(config), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "mn = 0.5" in err
    assert "unknown key 'mn' in the distribution (did you mean 'min'?)" in err
    assert "allowed: the keys uniform, normal, lognormal, min, max" in err
