"""Every folder knows its kind and every command respects it (mfsmc_jax.engine.folders): a
command given another kind's folder exits 2 with one line naming that kind and the command that
continues it, and changes no byte there; ``plot`` redraws an estimate's and a sensitivity run's
figures. In-process, with hand-written folders (each command's real folders carry their kind:
the kind assertions in test_sweep, test_estimate, test_sensitivity, test_margin, test_tune,
test_falsify and test_cli), so nothing here compiles."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax import cli
from mfsmc_jax.engine import folders

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "sweeps"

CONFIG = {
    "scenario": {"duration": 0.5},
    "sweep": {"seed": 0, "random": {"plant.mass_scale": {"uniform": [0.9, 1.1]}}},
}
# A manifest of each kind as the previous release wrote it (no "kind": inferred from its keys).
OLD_MANIFESTS = {
    "sweep": {"config": CONFIG, "overrides": [], "config_hash": "0", "chunk_size": 2, "n_flights": 4},
    "estimate": {
        "command": "estimate",
        "controller": "pid",
        "method": "crude",
        "budget": 4,
        "target_cov": 0.15,
        "seed": 0,
        "config": CONFIG,
        "overrides": ["duration=0.5"],
        "finished": False,
        "flights_done": 2,
    },
    "sensitivity": {
        "command": "sensitivity",
        "controller": "pid",
        "budget": 64,
        "seed": 0,
        "rows": 16,
        "n_flights": 64,
        "chunk_size": 16,
        "config": CONFIG,
        "overrides": [],
        "finished": False,
    },
    "margin": {"config": CONFIG, "axis": "delay.input", "lo": 0.0, "hi": 0.1, "bisection_steps": 3},
    "tune": {"config": CONFIG, "controller": "pid", "gains": {}, "effort": {}, "flights_per_candidate": 1},
    "falsify": {"config": CONFIG, "controller": "pid", "objective": "rms", "worst": {}},
    "simulate": None,  # the previous release wrote metrics.json, trace.parquet, flight.png only
}


def make_folder(path: Path, kind: str, old: bool) -> Path:
    """A folder of ``kind`` as its command leaves it part-way (a chunk or its files); ``old``: its
    manifest as the previous release wrote it, else with ``kind``."""
    path.mkdir(parents=True)
    manifest = OLD_MANIFESTS[kind]
    if kind == "simulate":
        (path / "metrics.json").write_text("{}")
        (path / "trace.parquet").write_bytes(b"PAR1")
        (path / "flight.png").write_bytes(b"png")
        manifest = None if old else {"kind": "simulate"}
    elif not old:
        manifest = {"kind": kind, **manifest}
    if manifest is not None:
        (path / "manifest.json").write_text(json.dumps(manifest))
    if kind in ("sweep", "sensitivity"):
        (path / "chunks" / "pid").mkdir(parents=True)
        (path / "chunks" / "pid" / "000000000-000000002.parquet").write_bytes(b"chunk")
    if kind == "estimate":
        (path / "chunks").mkdir()
        (path / "chunks" / "batch_000000.parquet").write_bytes(b"chunk")
    return path


def snapshot(folder: Path) -> dict[str, str]:
    """Every file and folder under ``folder``: relative path -> SHA-256 of its bytes ("dir")."""
    return {
        str(p.relative_to(folder)): "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
    }


def command_line(command: str, out: Path) -> list[str]:
    """The command line of ``command`` writing into ``out`` (``sweep-resume``: sweep --resume)."""
    return {
        "sweep": ["sweep", str(SWEEPS / "quick.toml"), "--out", str(out)],
        "sweep-resume": ["sweep", "--resume", "--out", str(out)],
        "estimate": [
            "estimate",
            str(SWEEPS / "estimate_mass.toml"),
            "--controller",
            "pid",
            "--out",
            str(out),
            "--resume",
        ],
        "sensitivity": [
            "sensitivity",
            str(SWEEPS / "sensitivity_paper.toml"),
            "--controller",
            "pid",
            "--out",
            str(out),
            "--resume",
        ],
        "margin": [
            "margin",
            str(SWEEPS / "margins.toml"),
            "--axis",
            "delay.input",
            "--lo",
            "0",
            "--hi",
            "0.1",
            "--out",
            str(out),
        ],
        "tune": ["tune", str(SWEEPS / "tune_pid_roll.toml"), "--controller", "pid", "--out", str(out)],
        "falsify": [
            "falsify",
            str(SWEEPS / "falsify_pid_delay.toml"),
            "--controller",
            "pid",
            "--out",
            str(out),
        ],
        "simulate": ["simulate", "--set", "duration=0.5", "--out", str(out)],
        "plot": ["plot", str(out)],
    }[command]


# What the one line names: the command that continues each kind (or that it has none).
CONTINUES = {
    "sweep": "mfsmc-jax sweep --resume --out {out}",
    "estimate": "mfsmc-jax estimate CONFIG.toml --controller pid --method crude --budget 4 "
    "--target-cov 0.15 --seed 0 --set duration=0.5 --out {out} --resume",
    "sensitivity": "mfsmc-jax sensitivity CONFIG.toml --controller pid --budget 64 --seed 0 --out {out} --resume",
    "margin": "margin has no --resume",
    "tune": "tune has no --resume",
    "falsify": "falsify has no --resume",
    "simulate": "only `mfsmc-jax simulate ... --out {out}` writes it",
}
COMMANDS = (
    "sweep",
    "sweep-resume",
    "estimate",
    "sensitivity",
    "margin",
    "tune",
    "falsify",
    "simulate",
    "plot",
)


@pytest.fixture
def no_device_setup(monkeypatch):
    """The backend of this process may be up already: choosing the device count is left out."""
    from mfsmc_jax.engine import parallel

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)


@pytest.mark.parametrize("old", [False, True], ids=["kind", "previous-release"])
def test_every_command_refuses_every_other_kind_and_changes_no_byte(old, tmp_path, capsys, no_device_setup):
    cases = 0
    for kind in folders.KINDS:
        for command in COMMANDS:
            if command.split("-")[0] == kind:
                continue
            out = make_folder(tmp_path / f"{kind}-{command}", kind, old)
            assert folders.folder_kind(out) == kind
            before = snapshot(out)
            code = cli.main(command_line(command, out))
            err = capsys.readouterr().err
            lines = [line for line in err.splitlines() if not line.startswith("warning:")]
            said = f"{command} on a {kind} folder: {err!r}"
            assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), said
            assert "Traceback" not in err, said
            if command == "plot" and kind in ("sweep", "estimate", "sensitivity"):  # unfinished runs
                what = {"sweep": "sweep", "estimate": "estimate", "sensitivity": "sensitivity run"}[kind]
                assert f"an unfinished {what}" in lines[0], said
            elif command == "plot":
                assert f"is a {kind} folder" in lines[0] and f"`mfsmc-jax {kind}`" in lines[0], said
            else:
                assert f"{out} is a{'n' if kind[0] == 'e' else ''} {kind} folder; " in lines[0], said
            if command != "plot" or kind in ("sweep", "estimate", "sensitivity"):
                assert CONTINUES[kind].format(out=out) in lines[0], said
            assert snapshot(out) == before, said
            cases += 1
    assert cases == len(folders.KINDS) * len(COMMANDS) - len(folders.KINDS) - 1  # sweep twice


def test_a_command_on_its_own_kind_of_folder_goes_on_to_its_own_checks(tmp_path, capsys, no_device_setup):
    """The kind check lets a command's own folder through: it meets that command's own rules."""
    out = make_folder(tmp_path / "tune", "tune", old=False)
    assert cli.main(command_line("tune", out)) == 2
    assert "not an empty folder" in capsys.readouterr().err
    out = make_folder(tmp_path / "sweep", "sweep", old=True)
    assert cli.main(command_line("sweep", out)) == 2
    assert "directory is not empty (use --resume" in capsys.readouterr().err


def test_a_folder_no_command_made_has_no_kind(tmp_path):
    assert folders.folder_kind(tmp_path / "missing") is None
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    assert folders.folder_kind(tmp_path / "mine") is None
    (tmp_path / "mine" / "manifest.json").write_text("[1, 2]")  # JSON, but not a manifest
    assert folders.folder_kind(tmp_path / "mine") is None
    folders.refuse_other_kind(tmp_path / "mine", "sweep")  # nothing to refuse


def test_plot_redraws_an_estimate_and_a_sensitivity_folder(tmp_path, capsys):
    rng = np.random.default_rng(0)
    est = make_folder(tmp_path / "est", "estimate", old=False)
    history = [
        {"flights": 2, "p": 0.5, "ci_low": 0.1, "ci_high": 0.9},
        {"flights": 4, "p": 0.25, "ci_low": 0.05, "ci_high": 0.7},
    ]
    (est / "estimate.json").write_text(json.dumps({"p_fail": 0.25, "history": history}))
    flights = pd.DataFrame({"flight": np.arange(4), "plant.mass_scale": rng.uniform(0.9, 1.1, 4)})
    flights["failed"] = [True, False, False, False]
    flights.to_parquet(est / "flights.parquet")
    before = snapshot(est)
    assert cli.main(["plot", str(est), "--format", "png"]) == 0
    after = snapshot(est)
    assert {k: v for k, v in after.items() if not k.startswith("figures")} == before
    assert {"figures/convergence.png", "figures/failures.png"} <= set(after)
    assert "the estimate folder's figures" in capsys.readouterr().out
    assert cli.main(["plot", str(est), "--x", "seed"]) == 2
    assert "--x: an option of a sweep folder's figures" in capsys.readouterr().err

    sens = make_folder(tmp_path / "sens", "sensitivity", old=True)
    rows = [
        {
            "parameter": p,
            "metric": m,
            "S1": 0.4,
            "S1_lo": 0.3,
            "S1_hi": 0.5,
            "ST": 0.5,
            "ST_lo": 0.4,
            "ST_hi": 0.6,
        }
        for m in ("rms_z", "unstable")
        for p in ("plant.mass_scale", "noise")
    ]
    pd.DataFrame(rows).to_parquet(sens / "sobol.parquet")
    before = snapshot(sens)
    assert cli.main(["plot", str(sens), "--format", "png", "--metric", "rms_z"]) == 0
    after = snapshot(sens)
    assert {k: v for k, v in after.items() if not k.startswith("figures")} == before
    assert "figures/sobol.png" in after
    assert cli.main(["plot", str(sens), "--metric", "rms_q"]) == 2
    assert "--metric 'rms_q': not a metric of this sensitivity run" in capsys.readouterr().err
