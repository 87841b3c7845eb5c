"""How many flights can ANY importance sampler over the parameters need, on a case whose failures
the noise makes random given the parameters? A diagnostic of the goals of issue 32 (``+-30%`` at
p ~ 2e-3 in 5,000 flights, at p ~ 2e-4 in 20,000, trusted), computed after the held-out judge.

With ``pi(z) = P(fail | z)`` (the noise realisation random, ``z`` the parameters), an importance
sampler over ``z`` with density ``q`` estimates ``p = E[pi(z)]`` by the mean of
``y = 1{fail} phi(z) / q(z)``. Its variance per flight, ``int phi^2 pi / q - p^2``, is smallest at
``q* ∝ phi sqrt(pi)`` (Lagrange), where ``E_q* y^2 = (E_phi sqrt(pi))^2``. So with
``R = (E sqrt(pi))^2 / p^2`` (1 for an indicator that is 0 or 1 given z, ``1 / p`` for one that
does not depend on z: crude Monte Carlo):

* the c.o.v. ``c`` needs at least ``N_c = (R - 1) / c^2`` flights, and
* the effective sample size ``(sum y)^2 / sum y^2`` of ``N`` flights is at most about
  ``N / R`` (its expectation ratio), so the default's floor of 200 needs ``N >= 200 R``.

No sampler over ``z`` alone does better, however it adapts; only sampling the noise too could.

**Exact** ``R`` for the analytic noisy cases (their ``pi`` is known: ``Phi((z1 + z2 - b) /
sigma)`` and the two-region one), by quadrature. **Estimated** ``R`` for the held-out simulator
cases, from their ground-truth crude flights (``z ~ phi``, ``benchmarks/holdout.py truth``): a
logistic regression of the failure on polynomial features of ``z`` of degree 1, 2 and 3 (maximum
likelihood, a 1e-6 ridge), ``R = (mean sqrt(pi_hat))^2 / (mean pi_hat)^2`` over the same flights;
the degree with the best 5-fold cross-validated log-likelihood is the estimate, the others show
how much it rests on the fit. (A fitted ``pi`` smoother than the truth gives a larger ``R``: the
estimate is not a proof, which is why every degree is shown.)

    python benchmarks/holdout_bound.py [--root /work/truth_runs]   # writes benchmarks/holdout_bound.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import integrate, optimize
from scipy.special import expit, ndtr, ndtri

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TARGET_COV, MIN_ESS = 0.15, 200.0  # the command's defaults (target c.o.v., mixture's ESS floor)
BUDGETS = {"p1e-2": 5000, "p1e-3": 8000, "p2e-4": 20000}  # the judge's goals (holdout.py GOALS)


def needs(r: float) -> dict[str, float]:
    return {"R": r, "flights_for_cov": (r - 1) / TARGET_COV**2, "flights_for_ess": MIN_ESS * r}


def analytic() -> dict[str, dict]:
    """The noisy analytic cases, exact (their ``pi(z)`` in closed form)."""
    out = {}
    for name, p, sigma, budget in (
        ("noisy 2-D sigma 1 2e-3 (tuning)", 2e-3, 1.0, 5000),
        ("noisy (validation, 1e-4)", 1e-4, 1.0, 20000),
    ):
        b = math.sqrt(2 + sigma**2) * float(ndtri(1 - p))  # z1 + z2 + sigma e > b; u = (z1 + z2) / sqrt 2

        def f(u: float, b: float = b, sigma: float = sigma) -> float:
            return (
                math.exp(-u * u / 2)
                / math.sqrt(2 * math.pi)
                * math.sqrt(ndtr((math.sqrt(2) * u - b) / sigma))
            )

        e_sqrt = integrate.quad(f, -10, 15, limit=200, points=[b / math.sqrt(2)])[0]
        out[name] = {"p": p, "budget": budget, **needs(e_sqrt**2 / p**2)}
    s, p_target = 0.5, 2e-4  # max(z1 + s e1, -z2 + s e2) > b (benchmarks/rare_mixture_dev.py noisy_two)
    b = math.sqrt(1 + s * s) * float(ndtri(math.sqrt(1 - p_target)))
    q = 1 - float(ndtr(b / math.sqrt(1 + s * s)))
    p = 1 - (1 - q) ** 2

    def g(z2: float, z1: float) -> float:
        pi = 1 - (1 - ndtr((z1 - b) / s)) * (1 - ndtr((-z2 - b) / s))
        return math.exp(-(z1 * z1 + z2 * z2) / 2) / (2 * math.pi) * math.sqrt(max(pi, 0.0))

    e_sqrt = integrate.dblquad(g, -9, 9, -9, 9, epsabs=1e-12)[0]
    out["noisy two regions 2-D 2e-4 (tuning)"] = {"p": p, "budget": 20000, **needs(e_sqrt**2 / p**2)}
    return out


def features(z: np.ndarray, degree: int) -> np.ndarray:
    cols = [np.ones(len(z))]
    for k in range(1, degree + 1):
        for idx in itertools.combinations_with_replacement(range(z.shape[1]), k):
            cols.append(np.prod(z[:, idx], axis=1))
    return np.column_stack(cols)


def fit_logistic(x: np.ndarray, y: np.ndarray, ridge: float = 1e-6) -> np.ndarray:
    def nll(beta: np.ndarray) -> tuple[float, np.ndarray]:
        eta = x @ beta
        loss = np.mean(np.logaddexp(0.0, eta) - y * eta) + 0.5 * ridge * beta[1:] @ beta[1:]
        grad = x.T @ (expit(eta) - y) / len(y)
        grad[1:] += ridge * beta[1:]
        return float(loss), grad

    beta0 = np.zeros(x.shape[1])
    beta0[0] = math.log(max(y.mean(), 1e-9) / (1 - y.mean()))
    return optimize.minimize(nll, beta0, jac=True, method="L-BFGS-B", options={"maxiter": 2000}).x


def loglik(x: np.ndarray, y: np.ndarray, beta: np.ndarray) -> float:
    eta = x @ beta
    return float(np.sum(y * eta - np.logaddexp(0.0, eta)))


def simulator(root: Path) -> dict[str, dict]:
    out = {}
    for case in BUDGETS:
        chunks = sorted((root / case).glob("seed_*/chunks/batch_*.parquet"))
        flights = pd.concat([pd.read_parquet(c, columns=["z0", "z1", "z2", "status"]) for c in chunks])
        z = flights[["z0", "z1", "z2"]].to_numpy(dtype=float)
        y = (flights["status"] == "unstable").to_numpy(dtype=float)
        folds = np.arange(len(y)) % 5
        rows = {}
        for degree in (1, 2, 3):
            x = features(z, degree)
            cv = sum(
                loglik(x[folds == f], y[folds == f], fit_logistic(x[folds != f], y[folds != f]))
                for f in range(5)
            )
            pi = expit(x @ fit_logistic(x, y))
            r = float(np.mean(np.sqrt(pi)) ** 2 / np.mean(pi) ** 2)
            rows[degree] = {"cv_loglik": cv, **needs(r)}
        best = max(rows, key=lambda k: rows[k]["cv_loglik"])
        out[case] = {
            "flights": len(y),
            "failures": int(y.sum()),
            "p": float(y.mean()),
            "budget": BUDGETS[case],
            "best_degree": best,
            **{k: v for k, v in rows[best].items() if k != "cv_loglik"},
            "by_degree": rows,
        }
        print(case, out[case], flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=Path("/work/truth_runs"))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "holdout_bound.json")
    args = ap.parse_args()
    exact = analytic()
    for k, v in exact.items():
        print(k, v)
    record = {
        "about": "the flights any importance sampler over the parameters needs (benchmarks/holdout_bound.py)",
        "target_cov": TARGET_COV,
        "min_ess": MIN_ESS,
        "analytic_exact": exact,
        "simulator_estimated": simulator(args.root),
    }
    args.out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
