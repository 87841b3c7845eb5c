"""UQpy on the analytic limit states: a second independent reliability library beside OpenTURNS
(``benchmarks/reliability_validation.py --references``), on the same nine cases.

    nice -n 10 python benchmarks/uqpy_references.py                    # every case, 200 runs
    python benchmarks/uqpy_references.py --replicates 1 --cases parabola --out /tmp/u.json

**Cases**: :func:`mfsmc_jax.analysis.limit_states.cases`, the failure event ``s(z) >= 1`` over
``z ~ N(0, I_d)``, given to UQpy as the performance function ``g(z) = 1 - s(z)`` (UQpy's failure:
``g < 0``; the boundary has probability 0). The noisy case is given as its deterministic
equivalent in ``d + 1 = 3`` dimensions (``case.expanded``: the noise an input, the same P), as the
OpenTURNS references do. Each evaluation is one sample through ``RunModel(PythonModel(...))``
(UQpy's serial Python workflow, :func:`margin` of this file).

**Methods** (UQpy 4.2, read from its source, ``UQpy/reliability``):

* ``FORM`` (``UQpy.reliability.taylor_series.FORM``): the HLRF design-point search from
  ``seed_u = (0.1, ..., 0.1)`` (OpenTURNS' starting point; at the origin two cases have no
  gradient), its defaults (central differences with step 0.01, at most 100 iterations, tolerances
  1e-3 on ``u``, ``beta`` and the gradient); ``p = Phi(-beta)``. UQpy appends a result also when
  the 100 iterations end unconverged, so ``converged`` (iterations < 100) is recorded.
* ``SORM`` (``UQpy.reliability.taylor_series.SORM`` on that FORM): Breitung's
  ``Phi(-beta) prod (1 + beta kappa_i)^(-1/2)`` from a finite-difference Hessian (step 0.01).
  Its ``calls`` include FORM's.
* ``SubsetSimulation`` (``UQpy.reliability.SubsetSimulation``) with
  ``ModifiedMetropolisHastings`` (the joint standard normal log-density as ``log_pdf_target``,
  UQpy's default proposal: a unit normal per component, 100 chains), 1,000 samples per level,
  conditional probability 0.1, ``max_level`` 10 (UQpy's default), as OpenTURNS' subset sampling
  was run; the first level is 1,000 independent standard normal draws (``samples_init``, as
  UQpy's own example does, UQpy warns without it). Replicate ``s`` draws ``samples_init`` from
  ``numpy.random.default_rng(s)`` and the chains from UQpy's ``random_state = s`` (NumPy's
  ``RandomState(s)``, another generator). Per run: UQpy's ``failure_probability`` and both of its
  c.o.v.s, ``independent_chains_CoV`` (the levels' squared c.o.v.s summed as if independent, each
  with Au & Beck's within-chain factor ``gamma``) and ``dependent_chains_CoV`` (the same with
  Shields et al.'s extra factor ``beta`` for chains that start from one seed). Each gives a
  normal interval ``p (1 -+ 1.96 cov)``; its coverage of the truth is counted per c.o.v. A run that
  raises is counted in ``errors`` (its first message kept), not raised.

**Replicates and rules (fixed before the replicates ran, in the commit that added this file)**:
200 seeded runs of ``SubsetSimulation`` per case (one run per case measured first, ``nice -n
10``: 0.1-0.4 s of CPU per run in 2-10 dimensions, 1.2 s in 50, SORM's Hessian in 50 dimensions
42 s once: about 11 minutes of one core for 200, within the 15 allowed). A row's coverage is compared with
:func:`~mfsmc_jax.analysis.limit_states.coverage_band` (3 binomial standard errors around 0.95:
[0.904, 0.996] at 200) and its mean with :data:`~mfsmc_jax.analysis.limit_states.MEAN_TOLERANCE`
(10%), the project's own rule, recorded per row and per c.o.v. (``passes_independent``,
``passes_dependent``) as a description of UQpy, not a test of it. The test
(``tests/test_reliability_validation.py``) asserts, fixed before any UQpy result was seen: the
record is of this build's limit states and this file; every case has FORM, SORM and a complete
subset row (200 runs, summaries that match the stored runs); FORM gives the truth of every linear
case (the planes, ``linear_10``, ``linear_50``, the expanded noisy plane) to a relative 1e-3;
on the parabola FORM gives ``Phi(-beta)`` and SORM Breitung's ``Phi(-beta) / sqrt(1 - beta kappa)``
to a relative 1e-2 (HLRF's tolerance 1e-3 on ``beta`` moves ``p`` by about ``beta`` 1e-3, the
finite-difference Hessian adds its own error). Nothing about the subset's coverage is asserted. (FORM and SORM are deterministic and were seen
in that one-run timing, before this file was committed: SORM raised on eight cases and gave 0.616
of the truth on the parabola. The rules above were written before that look and are kept; what
misses them is a strict xfail with its reason.) Per run the record also keeps how UQpy's chains
move (``outside``: the share of its MCMC states, levels >= 1, outside the level they sample;
``at_seed``: the share of the recorded conditional samples equal to their chain's seed).

Writes ``benchmarks/uqpy_references.json`` (``--out``): ``build`` (the build stamp of
``mfsmc_jax.analysis.limit_states`` and this file), ``uqpy`` (its version), ``rules`` and one row
per case (rows of other cases already stored are kept).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))  # PythonModel imports this file by its name

from mfsmc_jax import runtime  # noqa: E402
from mfsmc_jax.analysis import limit_states  # noqa: E402

DIGEST_MODULES = ("mfsmc_jax.analysis.limit_states",)
DIGEST_FILES = ("benchmarks/uqpy_references.py",)
REPLICATES = 200
PER_LEVEL, P0, CHAINS = 1000, 0.1, 100
SEED_U = 0.1  # FORM's starting point, each coordinate (OpenTURNS' in reliability_validation.py)
Z95 = 1.959963984540054

CALLS = [0]  # limit-state evaluations, counted by margin()
_SCORES: dict[str, Any] = {}


def _score(name: str) -> Any:
    """The score of case ``name``; the noisy case's expanded one (noise as the last input)."""
    if name not in _SCORES:
        c = limit_states.cases()[name]
        _SCORES[name] = c.expanded or c.make((0, 0))
    return _SCORES[name]


def margin(sample: np.ndarray, case: str) -> float:
    """UQpy's performance function of ``case`` at one sample ``(1, d)``: ``1 - s(z)`` (failure
    ``< 0``)."""
    z = np.atleast_2d(np.asarray(sample, dtype=np.float64))
    CALLS[0] += len(z)
    return float(1.0 - _score(case)(z, np.zeros(len(z), dtype=np.int64))[0])


def _model_module() -> Any:
    """This file as the module PythonModel imports (its ``CALLS`` is the one that counts)."""
    return importlib.import_module(Path(__file__).stem)


def _run_model(case: limit_states.Case) -> Any:
    from UQpy.run_model.model_execution.PythonModel import PythonModel
    from UQpy.run_model.RunModel import RunModel

    model = PythonModel(model_script=Path(__file__).name, model_object_name="margin", case=case.name)
    return RunModel(model=model)


def dimension(case: limit_states.Case) -> int:
    return case.d + (1 if case.expanded is not None else 0)


def taylor(case: limit_states.Case) -> dict[str, Any]:
    """FORM and SORM of ``case``: ``{"FORM": {...}, "SORM": {...}}`` with ``p``, ``over_true``,
    ``calls`` (FORM: ``beta``, ``iterations``, ``converged``, ``design_point_u``)."""
    from UQpy.distributions import Normal
    from UQpy.reliability.taylor_series import FORM, SORM

    d = dimension(case)
    calls = _model_module().CALLS
    calls[0] = 0
    form = FORM(
        distributions=[Normal() for _ in range(d)],
        runmodel_object=_run_model(case),
        seed_u=np.full(d, SEED_U),
    )
    p_form = float(form.failure_probability[-1])
    out: dict[str, Any] = {
        "FORM": {
            "p": p_form,
            "over_true": p_form / case.truth,
            "beta": float(form.beta[-1]),
            "iterations": int(form.iterations[-1]),
            "converged": bool(form.iterations[-1] < form.n_iterations),
            "design_point_u": [float(u) for u in np.ravel(form.design_point_u[-1])],
            "calls": calls[0],
        }
    }
    try:
        sorm = SORM(form_object=form)
    except Exception as error:  # UQpy's own failure (e.g. NaN curvatures), recorded, not raised
        out["SORM"] = {
            "p": None,
            "over_true": None,
            "calls": calls[0],
            "error": f"{type(error).__name__}: {error}",
        }
        return out
    p_sorm = complex(np.ravel(np.asarray(sorm.failure_probability))[-1])  # a list of one, in UQpy
    out["SORM"] = {
        "p": p_sorm.real,
        "imaginary": p_sorm.imag,  # eig of a non-symmetric finite-difference matrix may be complex
        "over_true": p_sorm.real / case.truth,
        "calls": calls[0],
        "error": None,
    }
    return out


def subset_run(case: limit_states.Case, seed: int) -> dict[str, Any]:
    """One ``SubsetSimulation`` of ``case`` as replicate ``seed``: ``p``, ``cov_independent``,
    ``cov_dependent``, ``levels``, ``calls``."""
    from UQpy.reliability import SubsetSimulation
    from UQpy.sampling import ModifiedMetropolisHastings

    d = dimension(case)
    calls = _model_module().CALLS
    calls[0] = 0
    x0 = np.random.default_rng(seed).standard_normal((PER_LEVEL, d))
    sampler = ModifiedMetropolisHastings(
        log_pdf_target=lambda x: -0.5 * np.sum(np.atleast_2d(x) ** 2, axis=1),
        dimension=d,
        n_chains=CHAINS,
        random_state=seed,
    )
    run = SubsetSimulation(
        runmodel_object=_run_model(case),
        sampling=sampler,
        samples_init=x0,
        conditional_probability=P0,
        nsamples_per_subset=PER_LEVEL,
    )
    # How the chains move (not counted as calls): the share of UQpy's own MCMC states (levels >= 1)
    # outside the level they sample, and of the recorded conditional samples (after each chain's
    # first) equal to their chain's seed.
    score = _score(case.name)
    outside, at_seed = [], []
    for level in range(1, len(run.samples)):
        chain = np.asarray(run.mcmc_objects[level].samples)
        g = 1.0 - score(chain, np.zeros(len(chain), dtype=np.int64))
        outside.append(np.mean(g > run.performance_threshold_per_level[level - 1]))
        rec = np.asarray(run.samples[level])
        at_seed.append(
            np.mean(np.all(rec[CHAINS:] == np.tile(rec[:CHAINS], (len(rec) // CHAINS - 1, 1)), axis=1))
        )
    return {
        "p": float(run.failure_probability),
        "cov_independent": float(run.independent_chains_CoV),
        "cov_dependent": float(run.dependent_chains_CoV),
        "levels": len(run.performance_threshold_per_level),
        "calls": calls[0],
        "outside": float(np.mean(outside)) if outside else math.nan,
        "at_seed": float(np.mean(at_seed)) if at_seed else math.nan,
    }


def summarize(truth: float, runs: list[dict[str, Any]], errors: list[str], replicates: int) -> dict[str, Any]:
    """The subset row of one case from its runs: coverage of ``p (1 -+ 1.96 cov)`` per c.o.v.,
    mean over the truth, empirical c.o.v., median calls, and the project's rule per c.o.v."""
    ps = np.array([r["p"] for r in runs])
    lo, hi = limit_states.coverage_band(replicates)
    row: dict[str, Any] = {
        "replicates": replicates,
        "errors": len(errors),
        "first_error": errors[0] if errors else None,
        "zero_estimates": int(np.sum(ps == 0)),
        "mean_over_true": float(np.mean(ps) / truth) if len(ps) else math.nan,
        "empirical_cov": float(np.std(ps, ddof=1) / np.mean(ps))
        if len(ps) > 1 and np.mean(ps) > 0
        else math.inf,
        "median_calls": float(np.median([r["calls"] for r in runs])) if runs else math.nan,
        "median_levels": float(np.median([r["levels"] for r in runs])) if runs else math.nan,
        "median_outside": float(np.median([r["outside"] for r in runs])) if runs else math.nan,
        "median_at_seed": float(np.median([r["at_seed"] for r in runs])) if runs else math.nan,
        "coverage_band": [lo, hi],
    }
    mean_ok = abs(row["mean_over_true"] - 1) <= limit_states.MEAN_TOLERANCE
    for kind in ("independent", "dependent"):
        covs = np.array([r[f"cov_{kind}"] for r in runs])
        covered = (ps * (1 - Z95 * covs) <= truth) & (truth <= ps * (1 + Z95 * covs))
        # an errored run gives no interval: it counts as not covering
        coverage = float(np.sum(covered) / replicates)
        row[f"coverage_{kind}"] = coverage
        row[f"median_cov_{kind}"] = float(np.median(covs)) if runs else math.nan
        row[f"nan_cov_{kind}"] = int(np.sum(~np.isfinite(covs)))
        row[f"passes_{kind}"] = bool(lo <= coverage <= hi and mean_ok)
    row["runs"] = {
        k: [float(f"{r[k]:.10g}") for r in runs] for k in ("p", "cov_independent", "cov_dependent")
    } | {"calls": [r["calls"] for r in runs], "seeds": [r["seed"] for r in runs]}
    return row


def case_row(case: limit_states.Case, replicates: int) -> dict[str, Any]:
    started = time.process_time()
    row: dict[str, Any] = {"case": case.name, "p_true": case.truth, "d": dimension(case)}
    row.update(taylor(case))
    runs, errors = [], []
    for seed in range(replicates):
        try:
            runs.append({"seed": seed, **subset_run(case, seed)})
        except Exception as error:  # UQpy's own failures, whatever their type: counted, not raised
            errors.append(
                f"seed {seed}: {type(error).__name__}: {(str(error).strip().splitlines() or [''])[0]}"
            )
    row["subset"] = summarize(case.truth, runs, errors, replicates)
    row["cpu_seconds"] = round(time.process_time() - started, 1)
    return row


def fmt(row: dict[str, Any]) -> str:
    s = row["subset"]
    return (
        f"{row['case']:12s} FORM {row['FORM']['over_true']:.4f} ({row['FORM']['calls']} calls) "
        f"SORM {row['SORM']['over_true'] or math.nan:.4f}; subset: coverage indep. {s['coverage_independent']:.3f} "
        f"dep. {s['coverage_dependent']:.3f}, mean/p {s['mean_over_true']:.3f}, c.o.v. {s['empirical_cov']:.3f} "
        f"(UQpy's median {s['median_cov_independent']:.3f} / {s['median_cov_dependent']:.3f}), "
        f"calls {s['median_calls']:.0f}, errors {s['errors']}, {row['cpu_seconds']} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--replicates", type=int, default=REPLICATES)
    ap.add_argument("--cases", nargs="+", default=None, choices=list(limit_states.cases()))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "uqpy_references.json")
    args = ap.parse_args()
    cases = limit_states.cases()
    record = json.loads(args.out.read_text()) if args.out.exists() else {}
    record["build"] = runtime.build_stamp(DIGEST_MODULES, DIGEST_FILES)
    record["uqpy"] = metadata.version("UQpy")
    record["rules"] = {
        "replicates": args.replicates,
        "per_level": PER_LEVEL,
        "conditional_probability": P0,
        "chains": CHAINS,
        "nominal": limit_states.NOMINAL,
        "sigmas": limit_states.SIGMAS,
        "mean_tolerance": limit_states.MEAN_TOLERANCE,
        "interval": "p (1 -+ 1.96 cov), cov UQpy's independent_chains_CoV or dependent_chains_CoV",
    }
    rows = {r["case"]: r for r in record.get("rows", [])}
    for name in args.cases or list(cases):
        row = case_row(cases[name], args.replicates)
        print(fmt(row), flush=True)
        rows[name] = row
        record["rows"] = [rows[n] for n in cases if n in rows]
        args.out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
