"""Simulator layer: fixed-wing kinematics (eq. 1), leaders and the batched flock."""

from fwflock.sim.flock import NEVER, Flock, Membership, spawn_followers
from fwflock.sim.kinematics import (
    FixedWingKinematics,
    action_bounds,
    action_to_setpoint,
    wrap_angle,
)
from fwflock.sim.leaders import (
    LEADER_SUITE,
    LEADERS,
    Leader,
    MixtureLeader,
    PathLeader,
    RandomLeader,
    ScheduleLeader,
    StraightLeader,
    TableLeader,
    make_leader,
    register_leader,
)
from fwflock.sim.scenarios import join_schedule

__all__ = [
    "LEADERS",
    "LEADER_SUITE",
    "NEVER",
    "FixedWingKinematics",
    "Flock",
    "Leader",
    "Membership",
    "MixtureLeader",
    "PathLeader",
    "RandomLeader",
    "ScheduleLeader",
    "StraightLeader",
    "TableLeader",
    "action_bounds",
    "action_to_setpoint",
    "join_schedule",
    "make_leader",
    "register_leader",
    "spawn_followers",
    "wrap_angle",
]
