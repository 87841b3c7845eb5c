"""The paper's conditions, as its section 4 states them, shared by several claims.

These are the paper's numbers, not tolerances: a claim module tests its claim at these values
(and keeps its own tolerances). Paper: "Model-Free Sliding Mode Control Algorithms including
Application to a Real-World Quadrotor" (CDSR'18, paper 112).
"""

from __future__ import annotations

PAPER_DELAY = 0.003  # s, paper 4.3: "a 3ms input delay"
PAPER_BIAS = 0.01  # rad/s, paper 4.3: gyro bias
PAPER_CF_TAU = 1.0  # s, paper 4.1: complementary filter time constant
PAPER_LAM = 1.0  # paper 4.3: "its current value of 1"
MFSMC_LAWS = ("mfsmc_input", "mfsmc_state")  # the paper's two MFSMC laws (4.2), by controller name
# the paper's feedback: the estimator's, not the truth, and the law reads the desired trajectory
ESTIMATED = (("feedback", "estimated"), ("reference_filter", "none"))
