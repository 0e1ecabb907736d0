"""fwflock: deep-RL flocking and collision avoidance for a dynamic squad of fixed-wing UAVs.

Reimplements Yan et al., "Flocking and Collision Avoidance for a Dynamic Squad of Fixed-Wing UAVs
Using Deep Reinforcement Learning" (PS-CACER + SEMP).
"""

from fwflock.config import ConfigError, RewardConfig, ScenarioConfig, SimConfig
from fwflock.mdp import FlockEnv, FlockParallelEnv, make_parallel_env
from fwflock.sim import Flock

__version__ = "0.2.0"

__all__ = [
    "ConfigError",
    "Flock",
    "FlockEnv",
    "FlockParallelEnv",
    "RewardConfig",
    "ScenarioConfig",
    "SimConfig",
    "__version__",
    "make_parallel_env",
]
