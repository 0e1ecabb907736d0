"""MDP layer: observations (eqs. 2-3), rewards (eqs. 6-8), the batched env and the PettingZoo adapter."""

from fwflock.mdp.env import FlockEnv, StepResult
from fwflock.mdp.observation import S_E_DIM, S_O_DIM, Observation, observe, others_index, unpad
from fwflock.mdp.pettingzoo_env import FlockParallelEnv, make_parallel_env
from fwflock.mdp.reward import Reward, collision_penalty, compute_reward, flocking_reward

__all__ = [
    "S_E_DIM",
    "S_O_DIM",
    "FlockEnv",
    "FlockParallelEnv",
    "Observation",
    "Reward",
    "StepResult",
    "collision_penalty",
    "compute_reward",
    "flocking_reward",
    "make_parallel_env",
    "observe",
    "others_index",
    "unpad",
]
