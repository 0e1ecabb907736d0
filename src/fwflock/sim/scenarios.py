"""Squad schedules for named test scenarios (who is in the squad, and from when)."""

from __future__ import annotations

from fwflock.config import ConfigError
from fwflock.sim.flock import NEVER


def join_schedule(n_initial: int, n_join: int = 0, join_at: int = 0) -> list[int]:
    """Join steps for ``n_initial`` followers present from step 0 plus ``n_join`` joining at ``join_at``.

    The paper's Fig. 5 test is ``join_schedule(4, 4, 100)``: 4 followers, 4 more join at step 100.

    Returns:
        A list of ``n_initial + n_join`` join steps, one per follower slot.
    """
    if n_initial < 1:
        raise ConfigError(f"n_initial must be >= 1 (got {n_initial})")
    if n_join < 0:
        raise ConfigError(f"n_join must be >= 0 (got {n_join})")
    if n_join and join_at < 1:
        raise ConfigError(f"join_at must be >= 1 when followers join (got {join_at})")
    return [0] * n_initial + [join_at] * n_join


__all__ = ["NEVER", "join_schedule"]
