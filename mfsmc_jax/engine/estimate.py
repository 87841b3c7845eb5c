"""Failure probability of one law under a distribution of uncertain parameters: a validated
:class:`~mfsmc_jax.config.estimate.EstimateJob` -> an :class:`EstimateRun` (the estimate and
every flight flown).

The sampler (:mod:`mfsmc_jax.analysis.rare`: crude, importance, subset) works in the standard
normal space of the ``d`` random axes and asks for batches of points; :class:`FlightScore` flies
each batch as ONE vmapped batch (:func:`mfsmc_jax.engine.uncertain.fly_points`, values
``x_j = F_j^-1(Phi(z_j))``) and scores it (:func:`mfsmc_jax.analysis.rare.event_scores`).

**Random streams** (:mod:`mfsmc_jax.streams`), both from ``--seed``: the sampler's numbers from
the probability root (tag 6, :class:`~mfsmc_jax.analysis.rare.Draws`), the flights' noise from
the estimate-noise root (tag 7) with the flight id the sampler gives each evaluation (0, 1, 2,
... in the order flown): every flight its own noise key, none shared with a sweep, tune's
held-out flights or falsify. ``sweep.seed`` is not read.

**Saved as it goes, resumed by replay.** Every batch flown is a file
``DIR/chunks/batch_<first id>.parquet`` (atomic), written before the sampler sees its scores, so
a Ctrl-C (the :class:`~mfsmc_jax.runtime.Interrupted` protocol: the batch in flight finishes and
is saved) loses nothing flown. ``--resume`` reads the chunks back and replays the sampler from
the start: its draws are counter-based, so it asks for the same batches, and those already flown
are answered from the files (:class:`~mfsmc_jax.analysis.rare.Recorder`'s cache) until it reaches
the first batch not flown, then it flies on. The replay is exact only for the same job: the
manifest records a digest of the config, the law, the method and its settings, the budget, the
target and the seed, and the build (:func:`mfsmc_jax.engine.sweep.build_record`), and
``--resume`` refuses a folder whose record differs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mfsmc_jax import __version__, streams
from mfsmc_jax.analysis import rare
from mfsmc_jax.analysis.score_check import poor_score_reason, score_share
from mfsmc_jax.config import ConfigError
from mfsmc_jax.config.estimate import EstimateJob
from mfsmc_jax.controllers import plugins
from mfsmc_jax.engine import folders, results
from mfsmc_jax.engine.sweep import build_changes, build_record
from mfsmc_jax.engine.uncertain import fly_points, padded_size, values_from_normal
from mfsmc_jax.runtime import Interrupted, run_interruptibly
from mfsmc_jax.streams import ESTIMATE_NOISE, PROBABILITY, Stream

CHUNKS = "chunks"


def job_digest(job: EstimateJob) -> str:
    """Hash (16 hex digits) of everything that decides which flights a run flies."""
    text = json.dumps(
        {
            "sweep": job.sweep.digest(),
            "controller": job.controller,
            "method": job.method,
            "settings": dict(job.settings),
            "budget": job.budget,
            "target_cov": job.target_cov,
            "seed": job.seed,
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class FlightScore:
    """The score function of the samplers: ``(z (n, d), ids (n,)) -> scores (n,)`` by flying
    the points (module docstring); writes each batch to ``folder/chunks`` before returning."""

    def __init__(
        self,
        job: EstimateJob,
        folder: Path | None,
        n_devices: int = 1,
        engine: Any = None,
        log: Callable[[str], None] | None = None,
        threaded: bool = False,
        fly: Callable[[np.ndarray, np.ndarray], pd.DataFrame] | None = None,
    ):
        self.replaced = fly  # tests: rows without flights (flight, z columns, score, failed)
        self.job, self.folder, self.n_devices, self.engine = job, folder, n_devices, engine
        self.log, self.threaded = log, threaded
        self.stream = Stream(job.seed, ESTIMATE_NOISE)
        metrics = job.sweep.params.metrics
        self.limits: tuple[float, float, Any] = (
            float(metrics.z_error_limit),
            float(metrics.tilt_limit),
            job.sweep.classify,
        )
        self.sizes: set[int] = set()
        self.kept: list[pd.DataFrame] = []  # the batches flown, without a folder to write them to
        self.failures = 0
        self.flown = 0
        self.started = time.perf_counter()

    def fly(self, z: np.ndarray, ids: np.ndarray) -> pd.DataFrame:
        """The rows of the flights at ``z`` with noise ids ``ids``: z columns, parameters,
        metrics, status, ``score``, ``failed``."""
        if self.replaced is not None:
            return self.replaced(z, ids)
        values = values_from_normal(self.job.sweep.random, z)
        rows = fly_points(
            self.job.sweep, self.job.controller, values, ids, self.stream, self.n_devices, self.engine
        )
        for j in range(z.shape[1]):
            rows.insert(1 + j, f"z{j}", z[:, j])
        rows["score"] = rare.event_scores(
            rows, self.job.event, *self.limits, dofs=tuple(self.job.settings["score_dofs"])
        )
        rows["failed"] = rows["score"] >= rare.THRESHOLD
        return rows

    def _save(self, rows: pd.DataFrame) -> np.ndarray:
        ids = np.asarray(rows["flight"], dtype=np.int64)
        failed = int(np.sum(np.asarray(rows["failed"], dtype=bool)))
        if self.folder is not None:
            results.write_table(self.folder / CHUNKS / f"batch_{ids[0]:09d}.parquet", rows)
        else:
            self.kept.append(rows)
        self.failures += failed
        self.flown += len(rows)
        if self.log is not None:
            dt = time.perf_counter() - self.started
            self.log(
                f"flew {len(rows)} flights (ids {ids[0]}..{ids[-1]}), {failed} failed; "
                f"{self.flown} flown in this run, {self.flown / max(dt, 1e-9):.0f} flights/s"
            )
        return rows["score"].to_numpy(np.float64)

    def __call__(self, z: np.ndarray, ids: np.ndarray) -> np.ndarray:
        size = padded_size(len(ids))
        if self.log is not None and size not in self.sizes:
            self.log(
                f"compiling the {self.job.controller} kernel for batches of {size} flights (or loading it)"
            )
        self.sizes.add(size)

        def compute() -> pd.DataFrame:
            return self.fly(z, ids)

        try:
            if self.threaded:
                what = f"the batch of {len(ids)} flights in flight"
                rows = run_interruptibly(compute, lambda: what, self.log or print)
            else:
                rows = compute()
        except Interrupted as e:
            if e.finished:  # the batch finished after the Ctrl-C: save it, then stop
                e.value = self._save(e.value)
            raise
        return self._save(rows)


@dataclasses.dataclass
class EstimateRun:
    """A finished or interrupted estimate: ``estimate`` is None when interrupted; ``flights``
    every flight flown (the sampler's labels beside the flights' columns)."""

    job: EstimateJob
    estimate: rare.Estimate | None
    flights: pd.DataFrame
    seconds: float
    flown_this_run: int
    interrupted: bool
    device: str
    manifest: dict[str, Any]


def read_chunks(folder: Path) -> pd.DataFrame:
    """Every batch flown into ``folder`` so far, by flight id."""
    files = sorted((folder / CHUNKS).glob("batch_*.parquet"))
    if not files:
        return pd.DataFrame()
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True).sort_values(
        "flight", ignore_index=True
    )


def job_changes(old: dict[str, Any], job: EstimateJob) -> list[str]:
    """What differs between the job a folder's manifest ``old`` records and ``job``
    (:func:`mfsmc_jax.engine.folders.setting_changes` for the config): ``"KEY differs (...)"``."""
    now = {
        "controller": ("--controller", job.controller),
        "method": ("--method", job.method),
        "budget": ("--budget", job.budget),
        "target_cov": ("--target-cov", job.target_cov),
        "seed": ("--seed", job.seed),
    }
    changes = [
        f"{option} differs ({old.get(key)!r} in the folder, {value!r} now)"
        for key, (option, value) in now.items()
        if old.get(key) != value
    ]
    was = old.get("settings", {})
    changes += [
        f"estimate.{key} differs ({was.get(key)!r} in the folder, {value!r} now)"
        for key, value in job.settings.items()
        if key not in now and was.get(key) != value
    ]
    described = {"config": job.sweep.raw, "overrides": list(job.sweep.overrides)}
    if old.get("config_hash") != job.sweep.digest():
        changes += folders.setting_changes(old, described) or ["the config differs"]
    return changes or ["the job's digest differs (another build's rule for it?)"]


def check_resume(job: EstimateJob, out: Path, resume: bool) -> dict[str, Any] | None:
    """The old manifest of a folder to resume (None: a new run); ConfigError when ``out`` is not
    empty without ``--resume``, or was started by another job or build."""
    manifest = out / "manifest.json"
    folders.refuse_other_kind(out, "estimate")
    if not out.exists() or not any(out.iterdir()):
        return None
    if not resume:
        raise ConfigError(
            f"--out {out}: directory is not empty (use --resume to continue it, or another --out)"
        )
    if not manifest.exists():
        raise ConfigError(f"--resume {out}: no manifest.json there; allowed: a folder an estimate wrote")
    old = results.load_manifest(out)
    if folders.manifest_kind(old) != "estimate":
        raise ConfigError(f"--resume {out}: the folder holds no estimate (its manifest has no kind)")
    if old.get("job_digest") != job_digest(job):
        raise ConfigError(folders.changes_message(out, job_changes(old, job), old))
    folders.refuse_changed_plugins(out, old.get("plugins", []), plugins.provenance(job.sweep.params))
    changed = build_changes(old, build_record(job.sweep))
    if changed:
        raise ConfigError(
            f"--resume {out}: its flights were made by another build ({'; '.join(changed)}); allowed: "
            f"resume with the build that started it, or a new --out"
        )
    return old


def run(
    job: EstimateJob,
    out: str | Path | None = None,
    n_devices: int = 1,
    log: Callable[[str], None] | None = None,
    threaded: bool = False,
    engine: Any = None,
    resume: bool = False,
    fly: Callable[[np.ndarray, np.ndarray], pd.DataFrame] | None = None,
) -> EstimateRun:
    """Estimate ``job``'s failure probability, saving every batch into ``out`` (module docstring).

    ``fly`` replaces the flights (tests: ``fly(z, ids)`` -> rows with ``flight``, the z columns,
    ``score`` and ``failed``); ``engine``: a Dask engine (one task per worker per
    batch); ``threaded``: a Ctrl-C waits for the batch in flight and saves it (the CLI)."""
    folder = Path(out) if out is not None else None
    old = check_resume(job, folder, resume) if folder is not None else None
    chunks = read_chunks(folder) if folder is not None and old is not None else pd.DataFrame()
    cache = dict(zip(chunks["flight"].astype(int), chunks["score"].astype(float))) if len(chunks) else {}
    if log is not None and cache:
        log(f"resuming {folder}: {len(cache)} flights already flown; replaying the sampler over them")
    device = engine.describe() if engine is not None else _local_device(n_devices)
    fs = FlightScore(job, folder, n_devices, engine, log, threaded, fly)
    manifest = {
        "kind": "estimate",  # mfsmc_jax.engine.folders
        "command": "estimate",
        "controller": job.controller,
        "method": job.method,
        "event": job.event.describe(),
        "seed": job.seed,
        "budget": job.budget,
        "target_cov": job.target_cov,
        "settings": dict(job.settings),
        "config": job.sweep.raw,
        "overrides": list(job.sweep.overrides),
        "config_hash": job.sweep.digest(),
        "job_digest": job_digest(job),
        "classify": dataclasses.asdict(job.sweep.classify),
        "streams": {
            "sampler": {"seed": job.seed, "tag": PROBABILITY},
            "noise": {"seed": job.seed, "tag": ESTIMATE_NOISE},
        },
        "package_version": __version__,
        "build": build_record(job.sweep),
        "device": device,
        "finished": False,
        **plugins.manifest_entry(job.sweep.params),
    }
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        results.write_json(folder / "manifest.json", manifest)
    rec = rare.Recorder(fs, len(job.paths), cache)
    draws = rare.Draws(*(int(w) for w in streams.root_data(job.seed, PROBABILITY)))
    started = time.perf_counter()
    est, interrupted = None, False
    try:
        est = rare.estimate(
            job.method, rec, draws, budget=job.budget, target_cov=job.target_cov, **job.method_settings()
        )
    except KeyboardInterrupt:
        interrupted = True
    seconds = time.perf_counter() - started
    labels = rec.table()
    if est is not None:
        check_score(est, labels, len(job.paths))
    if folder is not None:
        flown = read_chunks(folder)
    else:
        flown = pd.concat(fs.kept, ignore_index=True) if fs.kept else pd.DataFrame()
    table = _merge(labels, flown, job)
    manifest.update(
        finished=not interrupted,
        flights_done=int(len(table)),
        flights_this_run=int(rec.flown),
        seconds_this_run=round(seconds, 3),
    )
    return EstimateRun(job, est, table, seconds, rec.flown, interrupted, device, manifest)


FOLLOWS_THE_SCORE = ("importance", "subset", "mixture")  # their estimates depend on the score's levels


def check_score(est: rare.Estimate, labels: pd.DataFrame, d: int) -> None:
    """Record the score's quality on ``est`` (:func:`mfsmc_jax.analysis.score_check.score_share`:
    ``info["score_check"]``) and, for a method that followed the score to its failures (not crude,
    nor ``mixture``'s crude run after its pilot), the reason "a poor score" where the rule finds one."""
    check = score_share(labels, d)
    est.info["score_check"] = check
    crude = est.method == "crude" or est.info.get("stage") == "crude after the pilot"
    reason = poor_score_reason(check)
    if reason is not None and not crude and est.method in FOLLOWS_THE_SCORE:
        est.reasons.append(reason)


def _merge(labels: pd.DataFrame, flown: pd.DataFrame, job: EstimateJob) -> pd.DataFrame:
    """The sampler's rows (``id``, z, score, failed, labels) joined with the flights' columns."""
    if not len(flown):
        return labels.rename(columns={"id": "flight"}) if len(labels) else labels
    if not len(labels):
        return flown
    lab = labels.rename(columns={"id": "flight"}).drop(
        columns=[c for c in labels if c.startswith("z")] + ["score", "failed"]
    )
    return flown.merge(lab, on="flight", how="left")


def _local_device(n_devices: int) -> str:
    import jax

    return f"{n_devices} x {jax.local_devices()[0].device_kind} ({jax.default_backend()})"
