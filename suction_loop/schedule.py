"""The greedy-pick schedule of the paper's equation (1).

As printed, p = 1 - (aE + (aS - aE)) e^(-n/aD): the bracket closes early, so the schedule starts
at 20 % greedy and climbs to 100 %. The intended reading, p(n) = 1 - (aE + (aS - aE) e^(-n/aD)),
starts at 1 - aS = 20 % and settles at 1 - aE = 95 %, keeping 5 % exploration for ever. The
intended form is the default; the printed one is kept as ``form="printed"``.
"""

from __future__ import annotations

import math

from suction_train.errors import TrainError

A_E, A_S, A_D = 0.05, 0.8, 2000.0


def greedy_probability(
    n: int, *, form: str = "intended", a_e: float = A_E, a_s: float = A_S, a_d: float = A_D
) -> float:
    """Probability that pick ``n`` (counted from 0 over the whole run) is chosen by the networks."""
    decay = math.exp(-n / a_d)
    if form == "intended":
        return 1 - (a_e + (a_s - a_e) * decay)
    if form == "printed":
        return 1 - (a_e + (a_s - a_e)) * decay
    raise TrainError(f"unknown schedule form {form!r}; known: intended, printed")
