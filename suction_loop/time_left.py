"""How long a ``suction learn`` run has left, from the stage times it has recorded so far."""

from __future__ import annotations

from typing import Any

from suction_loop.config import LearnConfig

ROUND_STAGES = ("collect", "build", "sgpa", "fre-data", "fre", "test")


def _latest_round(config: LearnConfig, done: dict[str, Any]) -> int | None:
    finished = [r for r in range(1, config.rounds + 1) if all(f"r{r:02d}.{s}" in done for s in ROUND_STAGES)]
    return max(finished) if finished else None


def time_left(config: LearnConfig, done: dict[str, Any], starting: str = "") -> float | None:
    """Seconds until the run ends (the stage ``starting`` now included), or None while there is
    nothing to go by: before the first round has finished, or with warm starts before the second
    (the first trains from scratch, for longer).

    Each stage is expected to take as long as it did in the latest finished round, except SGPA-Net's
    training, which sees every pick so far and so grows with the round's number; the final tests
    take the round test's time per pick. A run that reaches ``target_success`` skips the rounds
    left, which the estimate counts until the final tests start."""
    latest = _latest_round(config, done)
    warm = config.sgpa.warm_epochs is not None or config.fre.warm_epochs is not None
    if latest is None or (warm and latest < 2):
        return None
    seconds = {s: float(done[f"r{latest:02d}.{s}"].get("seconds", 0.0)) for s in ROUND_STAGES}
    left = 0.0
    for r in range(1, config.rounds + 1):
        for s in ROUND_STAGES:
            if f"r{r:02d}.{s}" not in done and not starting.startswith("final."):
                left += seconds[s] * (r / latest if s == "sgpa" else 1.0)
    per_test_pick = seconds["test"] / max(int(done[f"r{latest:02d}.test"].get("picks", 0)), 1)
    finals = [f"final.{side}.{policy}" for side, policy, _ in config.final_tests()]
    left += sum(config.loop.final_picks * per_test_pick for name in finals if name not in done)
    return left


__all__ = ["ROUND_STAGES", "time_left"]
