"""The command line end to end: one short flight on sweeps/default.toml, and user mistakes.

The successful run is a subprocess (its persistent-compilation-cache settings stay out of this
process) shared by the tests of its outputs; the mistakes go through ``main()`` in-process and
fail before anything compiles.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax import cli
from mfsmc_jax.plotting.flights import flight_figure

REPO = Path(__file__).resolve().parents[1]
DEFAULT_TOML = REPO / "sweeps" / "default.toml"
DURATION = 2.0
TRACE_EVERY = 4

STATES = ("x", "y", "z", "phi", "theta", "psi", "xd", "yd", "zd", "phid", "thetad", "psid")
DOFS = ("z", "phi", "theta", "psi")
REQUIRED_COLUMNS = (
    ("t",)
    + STATES
    + tuple(f"{d}{s}_est" for d in DOFS for s in ("", "d", "dd"))
    + tuple(f"{d}_ref" for d in DOFS)
    + ("U1", "U2", "U3", "U4")
)
CORE_METRICS = [
    n for names in ([f"{p}_{d}" for d in DOFS] for p in ("rms", "rms_est", "max", "final")) for n in names
] + ["effort_U1", "effort_U2", "effort_U3", "effort_U4", "sat_frac"]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """One CLI run: (completed process, output folder, cache folder)."""
    tmp = tmp_path_factory.mktemp("cli")
    out, cache = tmp / "out", tmp / "cache"
    env = {**os.environ, "MFSMC_JAX_CACHE": str(cache)}
    argv = [
        sys.executable,
        "-m",
        "mfsmc_jax.cli",
        "simulate",
        str(DEFAULT_TOML),
        "--set",
        f"duration={DURATION:g}",
        "--out",
        str(out),
        "--seed",
        "0",
    ]
    proc = subprocess.run(argv, cwd=tmp, env=env, capture_output=True, text=True, timeout=600)
    return proc, out, cache


@pytest.mark.slow
def test_simulate_succeeds_and_writes_its_files(flight):
    proc, out, cache = flight
    assert proc.returncode == 0, proc.stderr
    for name in ("metrics.json", "trace.parquet", "flight.png"):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "manifest.json").read_text())["kind"] == "simulate"
    assert any(cache.iterdir()), "the persistent compilation cache stayed empty"


def test_trace_has_the_required_columns(flight):
    _, out, _ = flight
    trace = pd.read_parquet(out / "trace.parquet")
    missing = [c for c in REQUIRED_COLUMNS if c not in trace.columns]
    assert not missing
    n_rows = int(round(DURATION * 400)) // TRACE_EVERY
    assert len(trace) == n_rows
    np.testing.assert_allclose(np.diff(trace["t"]), TRACE_EVERY / 400.0, rtol=1e-4)
    assert np.isfinite(trace[list(REQUIRED_COLUMNS)].to_numpy()).all()


def test_metrics_json_is_finite_and_matches_the_printed_table(flight):
    proc, out, _ = flight
    record = json.loads((out / "metrics.json").read_text())
    metrics = record["metrics"]
    for name in CORE_METRICS:
        assert isinstance(metrics[name], float) and math.isfinite(metrics[name]), name
    assert metrics["diverged"] is False and metrics["t_fail"] is None

    printed = {}
    lines = proc.stdout.splitlines()
    for _, rows in cli.metric_rows(list(metrics)):
        for label, fields in rows:
            line = next((ln for ln in lines if ln.startswith(label)), None)
            if line is None:  # rows of NaN only are not printed
                assert all(metrics[f] is None for f in fields), label
                continue
            printed.update(zip(fields, line[cli.LABEL_WIDTH :].split()))
    for name in CORE_METRICS:
        assert float(printed[name]) == pytest.approx(metrics[name], rel=1e-5, abs=1e-12), name
    assert printed["diverged"] == "no"

    assert record["scenario"]["duration"] == DURATION
    assert record["scenario"]["delay"]["input"] == 0.003
    assert record["run"]["overrides"] == [f"duration={DURATION:g}"]
    assert record["run"]["seed"] == 0
    assert {"mfsmc_jax", "jax", "numpy", "python"} <= set(record["versions"])


def test_flight_figure_overlays_labelled_flights(flight):
    _, out, _ = flight
    trace = pd.read_parquet(out / "trace.parquet")
    fig = flight_figure({"pid": trace, "pid, shifted": trace.assign(z=trace["z"] + 0.1)}).figure
    axes = fig.get_axes()
    assert len(axes) == 8
    assert [ln.get_label() for ln in axes[0].get_lines()] == ["pid", "pid, shifted", "desired"]
    assert axes[0].get_ylabel() == "z [m]" and axes[6].get_xlabel() == "t [s]"


# --------------------------------------------------------------------------------------------
# Mistakes: exit status 2 and one line on stderr


def simulate_args(*extra: str) -> list[str]:
    return ["simulate", str(DEFAULT_TOML), "--set", "duration=2", *extra]


BAD_COMMAND_LINES = {
    "unknown key": (simulate_args("--set", "plant.mas=0.5"), "plant.mas"),
    "wrong type": (simulate_args("--set", "delay.input=true"), "delay.input = true"),
    "negative delay": (simulate_args("--set", "delay.input=-0.001"), "delay.input = -0.001"),
    "zero rate": (simulate_args("--set", "control_rate=0"), "control_rate = 0"),
    "NaN": (simulate_args("--set", "sensors.noise_scale=nan"), "sensors.noise_scale = nan"),
    "unknown controller": (simulate_args("--set", "controller=pidd"), '"pidd"'),
    "unknown --controller": (simulate_args("--controller", "pidd"), "--controller"),
    "delay over max_delay": (simulate_args("--set", "delay.input=0.1"), "max_delay"),
    "missing file": (["simulate", "nope.toml"], "nope.toml: scenario file not found"),
    "bad override": (simulate_args("--set", "delay.input"), "expected key=value"),
    "bad seed": (simulate_args("--seed", "-3"), "--seed"),
    "seed over 32 bits": (
        simulate_args("--seed", str(2**32)),
        "'4294967296': allowed: an integer in [0, 4294967295]",
    ),
    "bad flight": (simulate_args("--flight", str(2**31)), "--flight"),
    "bad trace-every": (simulate_args("--trace-every", "0"), "--trace-every"),
    "trace-every too long": (simulate_args("--trace-every", "100000"), "allowed: 1..800"),
    "unknown option": (simulate_args("--durtion", "3"), "--durtion"),
    "no command": ([], "required"),
    "unknown command": (["simulat"], "simulat"),
}


@pytest.mark.parametrize("argv, part", BAD_COMMAND_LINES.values(), ids=BAD_COMMAND_LINES.keys())
def test_user_mistake_gives_one_line_and_exit_2(argv, part, capsys, tmp_path):
    status = cli.main(argv + ["--out", str(tmp_path / "out")] if argv else argv)
    captured = capsys.readouterr()
    assert status == 2
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert part in lines[0]
    assert "Traceback" not in captured.err


def test_malformed_toml_names_file_and_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("duration = 2\n[delay\ninput = 0.003\n")
    assert cli.main(["simulate", str(path)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {path}:2: malformed TOML")


def test_mistake_in_a_real_process_has_no_traceback(tmp_path):
    argv = [
        sys.executable,
        "-m",
        "mfsmc_jax.cli",
        "simulate",
        str(DEFAULT_TOML),
        "--set",
        "delay.input=-1",
        "--out",
        str(tmp_path),
    ]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: --set delay.input = -1: out of range")
    assert len(proc.stderr.splitlines()) == 1


def test_help_exits_0(capsys):
    assert cli.main(["simulate", "--help"]) == 0
    assert "--trace-every" in capsys.readouterr().out


def test_every_help_text_prints(capsys):
    """The top-level --help and every command's (argparse %-formats help strings: a lone "%"
    in one made `mfsmc-jax --help` a traceback)."""
    assert cli.main(["--help"]) == 0
    commands = re.findall(r"^    (\w+)", capsys.readouterr().out, flags=re.M)
    assert {"simulate", "sweep", "estimate", "sensitivity"} <= set(commands)
    for command in commands:
        assert cli.main([command, "--help"]) == 0, command
        assert "usage:" in capsys.readouterr().out
