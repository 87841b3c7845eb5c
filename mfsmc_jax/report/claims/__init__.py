"""The registry of the paper's claims: one module per claim, in report order.

A claim module holds everything about its claim, and nothing else does:

* ``CLAIM``: its :class:`~mfsmc_jax.report.claim.Claim` (key, letter, title, the paper's section
  and words, how the claim is read into checks, its tolerances in one phrase);
* ``ROLES``: the :class:`~mfsmc_jax.report.runs.Role` of every sweep it reads (its main sweep and
  its explanation tests), each named ``<claim key>[:variant]``;
* its tolerances, as constants at the top of the module, fixed before the results were seen;
* ``evaluate(runs) -> ClaimResult``: numbers, then checks (hence the verdict), then the prose and
  tables (written through :class:`mfsmc_jax.report.markdown.Section`); what a figure needs goes
  into ``ClaimResult.data``;
* ``figure(result, folder) -> Path | None``, or ``figure = None``: its PNG, drawn from
  ``result.data`` (nothing is recomputed).

Adding a claim is adding one module and one line in :data:`MODULES`.
"""

from __future__ import annotations

from mfsmc_jax.report.claim import Claim
from mfsmc_jax.report.claims import (
    error_budget,
    fig1,
    hardware,
    hosm,
    lambda_slope,
    mfsmc_offset,
    mfsmc_pair,
    pid_offset,
    pid_vs_mfsmc,
)
from mfsmc_jax.report.runs import Role

MODULES = (
    pid_offset,  # (a)
    mfsmc_pair,  # (b)
    mfsmc_offset,  # (c)
    lambda_slope,  # (d)
    hosm,  # (e)
    pid_vs_mfsmc,  # (f)
    error_budget,  # (f') claim (f) with the reference filter for every law; the error budgets
    fig1,  # (g)
    hardware,  # (h)
)

# "How to read this" sums up the claims' tolerances in this order (the two offset definitions
# first); a claim left out states its tolerances in its own checks and table captions.
TOLERANCE_ORDER = (pid_offset, mfsmc_offset, mfsmc_pair, pid_vs_mfsmc)

CLAIMS: dict[str, Claim] = {m.CLAIM.key: m.CLAIM for m in MODULES}
ROLES: dict[str, Role] = {r.name: r for m in MODULES for r in m.ROLES}


def tolerances() -> list[str]:
    """The tolerance phrases of "How to read this": those of :data:`TOLERANCE_ORDER`, then those
    of any other claim, in report order."""
    rest = [m for m in MODULES if m not in TOLERANCE_ORDER]
    return [m.CLAIM.tolerance for m in (*TOLERANCE_ORDER, *rest) if m.CLAIM.tolerance]


def _check_registry() -> None:
    keys = [m.CLAIM.key for m in MODULES]
    if len(set(keys)) != len(keys):
        raise ValueError(f"claims registry: a claim key twice in {keys}")
    for m in MODULES:
        for r in m.ROLES:
            if r.claim != m.CLAIM.key:
                raise ValueError(
                    f"claims registry: role {r.name!r} of {m.__name__} is not named "
                    f"after its claim {m.CLAIM.key!r}"
                )
    if len(ROLES) != sum(len(m.ROLES) for m in MODULES):
        raise ValueError("claims registry: a role name twice")


_check_registry()
