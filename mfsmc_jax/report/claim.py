"""What a claim of the paper is, and how its verdict is reached.

A :class:`Claim` is the paper's statement (its words, where it stands) and the way it is read into
checks. A claim module (:mod:`mfsmc_jax.report.claims`) turns the results folders into a
:class:`ClaimResult`: its numbers, a short list of :class:`Check`, the prose around them and what a
figure needs.

Verdict rule
------------
Each claim is turned into a short list of checks, each a yes/no test on the numbers with a
tolerance fixed in its claim module in advance (constants at the top of each module; they were not
fitted to the results). The verdict is **reproduced** when every check passes, **partly
reproduced** when some but not all pass, and **not reproduced** when none passes. A check whose
data are missing is left out; a claim with no evaluable check is **not evaluated**.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_EVALUATED = (
    "reproduced",
    "partly reproduced",
    "not reproduced",
    "not evaluated",
)


@dataclasses.dataclass(frozen=True)
class Claim:
    key: str
    letter: str
    title: str
    section: str
    quote: str
    reading: str  # how the claim is read into checks
    tolerance: str = ""  # its tolerances in one phrase, for the report's "How to read this"


@dataclasses.dataclass
class Check:
    text: str
    passed: bool | None  # None: not evaluable (data missing)
    detail: str = ""


def verdict(checks: Sequence[Check]) -> str:
    """The verdict rule of the module docstring."""
    done = [c.passed for c in checks if c.passed is not None]
    if not done:
        return NOT_EVALUATED
    if all(done):
        return REPRODUCED
    return PARTLY if any(done) else NOT_REPRODUCED


@dataclasses.dataclass
class ClaimResult:
    claim: Claim
    checks: list[Check]
    body: list[str]  # Markdown blocks of the measurements
    explain: list[str]  # Markdown blocks: modelling choices and explanation tests
    runs: list  # the mfsmc_jax.report.runs.Run objects the claim used
    key_numbers: str = ""  # one line for the summary table
    data: dict[str, Any] = dataclasses.field(default_factory=dict)  # what the figure draws
    missing: list = dataclasses.field(default_factory=list)  # Roles of its sweeps not given

    @property
    def verdict(self) -> str:
        return verdict(self.checks)

    @property
    def shown_verdict(self) -> str:
        """The verdict, marked when some of the sweeps its checks read were not given: it then
        rests on part of its inputs only (a check without data is left out, which can flip the
        verdict). Folders no check reads (``Role.verdict`` False) do not mark it."""
        lacking = [r for r in self.missing if getattr(r, "verdict", True)]
        if not lacking or self.verdict == NOT_EVALUATED:
            return self.verdict
        return f"{self.verdict} (partial inputs: {len(lacking)} of its sweeps missing)"


def missing(claim: Claim, role: str) -> ClaimResult:
    """The result of a claim whose main sweep was not given."""
    return ClaimResult(claim, [], [f"No results for the main sweep (role `{role}`): not evaluated."], [], [])
