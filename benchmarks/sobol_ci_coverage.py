"""Coverage of ``mfsmc-jax sensitivity``'s 95% bootstrap intervals, two-sided (too narrow and too
wide both fail), on two functions with analytic indices.

    python benchmarks/sobol_ci_coverage.py [--reps 300] [--case ishigami indicator] [--json FILE]

No flights: each repetition builds the design of ``n`` rows with its own seed (another scrambling
of the Sobol' points and other noise ids, :func:`mfsmc_jax.engine.sensitivity.design_table`),
evaluates the function on it and computes the indices and their intervals as the command does
(:func:`~mfsmc_jax.engine.sensitivity.sobol_indices`), at 256 and 1,024 rows.

**ishigami**: ``sin x1 + 7 sin^2 x2 + 0.1 x3^4 sin x1``, inputs uniform on ``[-pi, pi]``:
``S1 = 0.3139, 0.4424, 0``, ``ST = 0.5576, 0.4424, 0.2437`` (the ``noise`` row is exactly 0 with a
flat interval and is not judged).

**indicator**: a failure indicator ``Y = 1{x1 + 0.8 log x2 + 0.5 x3 + 0.6 W > t}`` with
``x1 ~ normal(0, 1)``, ``x2 ~ lognormal(0, 1)`` and ``x3 ~ uniform(-1, 1)`` through their axes'
inverse CDFs (non-uniform inputs), ``W`` a standard normal of the row's noise id (the design's
``noise`` input: ``A`` and ``AB_i`` share it, ``AB_noise`` takes ``B``'s), ``t`` set for
``P(Y = 1) = 0.1``. The analytic indices (:func:`indicator_truth`) are one-dimensional integrals
over the terms' densities on a grid (``T_i`` the term of input ``i``, ``S`` the sum of the
others): ``S1_i = Var_x P(T_i + S > t | T_i = x) / (p (1 - p))``,
``ST_i = E_s[q(s) (1 - q(s))] / (p (1 - p))`` with ``q(s) = P(T_i > t - s)``.

**The rule** (fixed before these cases ran; ``R`` repetitions, ``SE = sqrt(0.95 x 0.05 / R)``),
per (case, rows, index, input):

* not too narrow: coverage >= 0.95 - 3 SE;
* not too wide: coverage <= 0.95 + 3 SE, and the mean interval width at most :data:`WIDE_RATIO`
  (1.5) times ``2 x 1.96 x`` the standard deviation of the index over the ``R`` designs (the
  true sampling spread: the width a correct interval has).

Known before the run (the record this replaces: at 1,024 rows an Ishigami interval's half-width
was 3 to 7 times 1.96 x the RMS error): the Ishigami rows at 1,024 rows are expected to fail the
too-wide rule (the bootstrap resamples the scrambled Sobol' rows as if independent, while their
errors shrink faster). ``tests/test_sensitivity.py`` recomputes the verdict of every stored row
from its numbers and these constants.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import signal, stats

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mfsmc_jax import streams  # noqa: E402
from mfsmc_jax.config.sweep import Axis  # noqa: E402
from mfsmc_jax.engine import sensitivity as es  # noqa: E402

NOMINAL = 0.95
WIDE_RATIO = 1.5
Z95 = 1.959964
ROWS = (256, 1024)
ISHIGAMI = {"S1": (0.3139, 0.4424, 0.0), "ST": (0.5576, 0.4424, 0.2437)}
IND_COEF = (1.0, 0.8, 0.5, 0.6)  # x1, log x2, x3, W
IND_P = 0.1


def bounds(reps: int) -> tuple[float, float]:
    se = math.sqrt(NOMINAL * (1 - NOMINAL) / reps)
    return NOMINAL - 3 * se, NOMINAL + 3 * se


def verdict(coverage: float, width: float, sd: float, reps: int) -> dict:
    """The rule of the module docstring for one row."""
    floor, ceiling = bounds(reps)
    ratio = width / (2 * Z95 * sd) if sd > 0 else math.inf
    narrow_ok = coverage >= floor
    wide_ok = coverage <= ceiling and ratio <= WIDE_RATIO
    return {
        "floor": floor,
        "ceiling": ceiling,
        "width_ratio": ratio,
        "not_too_narrow": narrow_ok,
        "not_too_wide": wide_ok,
        "passes": narrow_ok and wide_ok,
    }


def ishigami_axes() -> list[Axis]:
    return [
        Axis(name, "random", dist="uniform", args=(-math.pi, math.pi), lo=-math.pi, hi=math.pi)
        for name in ("x1", "x2", "x3")
    ]


def ishigami(design) -> np.ndarray:
    x1, x2, x3 = (design[n].to_numpy() for n in ("x1", "x2", "x3"))
    return np.sin(x1) + 7.0 * np.sin(x2) ** 2 + 0.1 * x3**4 * np.sin(x1)


def indicator_axes() -> list[Axis]:
    return [
        Axis("x1", "random", dist="normal", args=(0.0, 1.0)),
        Axis("x2", "random", dist="lognormal", args=(0.0, 1.0)),
        Axis("x3", "random", dist="uniform", args=(-1.0, 1.0), lo=-1.0, hi=1.0),
    ]


def noise_of(ids: np.ndarray) -> np.ndarray:
    """A standard normal per noise id (Threefry under a fixed key): the row's noise."""
    w1, w2 = streams.threefry2x32_numpy(7, 11, np.asarray(ids, dtype=np.uint32), 0)
    return streams.standard_normal(streams.unit_uniform(w1, w2))


def _grid_terms(step: float = 2e-3, half: float = 12.0):
    """The grid and each term's density on it (x1, 0.8 log x2, 0.5 x3, 0.6 W)."""
    x = np.arange(-half, half + step / 2, step)
    a1, a2, a3, aw = IND_COEF
    dens = [
        stats.norm.pdf(x, scale=a1),
        stats.norm.pdf(x, scale=a2),
        np.where(np.abs(x) <= a3, 1.0 / (2 * a3), 0.0),
        stats.norm.pdf(x, scale=aw),
    ]
    return x, [d / (d.sum() * step) for d in dens], step


def _conv(parts: list[np.ndarray], step: float) -> np.ndarray:
    out = parts[0]
    for d in parts[1:]:
        out = signal.fftconvolve(out, d, mode="same") * step
    return np.clip(out, 0.0, None)


def indicator_threshold() -> float:
    x, dens, step = _grid_terms()
    cdf = np.cumsum(_conv(dens, step)) * step
    return float(np.interp(1 - IND_P, cdf, x))


def indicator_truth() -> dict[str, tuple[float, ...]]:
    """The analytic S1 and ST of x1, x2, x3 and the noise (module docstring)."""
    x, dens, step = _grid_terms()
    t = indicator_threshold()
    v = IND_P * (1 - IND_P)
    s1, st = [], []
    for i in range(4):
        rest = _conv([d for j, d in enumerate(dens) if j != i], step)
        cdf_rest = np.cumsum(rest) * step
        cdf_i = np.cumsum(dens[i]) * step
        given = 1 - np.interp(t - x, x, cdf_rest)  # P(Y = 1 | T_i = x)
        mean = np.sum(dens[i] * given) * step
        s1.append(float(np.sum(dens[i] * (given - mean) ** 2) * step / v))
        q = 1 - np.interp(t - x, x, cdf_i)  # P(T_i > t - s) at s = x
        st.append(float(np.sum(rest * q * (1 - q)) * step / v))
    return {"S1": tuple(s1), "ST": tuple(st)}


def indicator(design) -> np.ndarray:
    a1, a2, a3, aw = IND_COEF
    g = a1 * design["x1"].to_numpy() + a2 * np.log(design["x2"].to_numpy()) + a3 * design["x3"].to_numpy()
    g = g + aw * noise_of(design["noise_id"].to_numpy())
    return (g > indicator_threshold()).astype(np.float64)


CASES = {
    "ishigami": (ishigami_axes, ishigami, lambda: ISHIGAMI, ("x1", "x2", "x3")),
    "indicator": (indicator_axes, indicator, indicator_truth, ("x1", "x2", "x3", es.NOISE_INPUT)),
}


def run(case: str, n: int, reps: int) -> list[dict]:
    make_axes, f, truth_of, judged = CASES[case]
    axes, truth = make_axes(), truth_of()
    inputs = (*(a.path for a in axes), es.NOISE_INPUT)
    est = {(k, i): [] for k in ("S1", "ST") for i in range(len(judged))}
    hits = {key: [] for key in est}
    widths = {key: [] for key in est}
    for seed in range(reps):
        design = es.design_table(axes, n, seed)
        table = es.sobol_indices(design, {"y": f(design)}, inputs, seed).table
        for k, i in est:
            r = table.iloc[i]
            est[(k, i)].append(float(r[k]))
            hits[(k, i)].append(bool(r[f"{k}_lo"] <= truth[k][i] <= r[f"{k}_hi"]))
            widths[(k, i)].append(float(r[f"{k}_hi"] - r[f"{k}_lo"]))
    rows = []
    for k, i in est:
        e = np.asarray(est[(k, i)])
        coverage, width, sd = (
            float(np.mean(hits[(k, i)])),
            float(np.mean(widths[(k, i)])),
            float(np.std(e, ddof=1)),
        )
        rows.append(
            dict(
                case=case,
                rows=n,
                index=k,
                input=judged[i],
                truth=truth[k][i],
                coverage=coverage,
                mean_width=width,
                sd=sd,
                mean_error=float(np.mean(e) - truth[k][i]),
                rms_error=float(np.sqrt(np.mean((e - truth[k][i]) ** 2))),
                reps=reps,
                **verdict(coverage, width, sd, reps),
            )
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=300)
    ap.add_argument("--case", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--rows", nargs="+", type=int, default=list(ROWS))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows = [r for case in args.case for n in args.rows for r in run(case, n, args.reps)]
    print(
        f"{'case':>9} {'rows':>5} {'index':>5} {'input':>5} {'truth':>7} {'cover':>6} {'width':>6} {'ratio':>6}"
    )
    for r in rows:
        said = "" if r["passes"] else ("  TOO NARROW" if not r["not_too_narrow"] else "  TOO WIDE")
        print(
            f"{r['case']:>9} {r['rows']:5d} {r['index']:>5} {r['input']:>5} {r['truth']:7.4f} "
            f"{r['coverage']:6.3f} {r['mean_width']:6.3f} {r['width_ratio']:6.2f}{said}"
        )
    if args.json:
        from mfsmc_jax.runtime import build_stamp  # the digest tests/test_sensitivity.py checks

        stamp = build_stamp(("mfsmc_jax.engine.sensitivity",), ("benchmarks/sobol_ci_coverage.py",))
        args.json.write_text(json.dumps({"build": stamp, "rows": rows}, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
