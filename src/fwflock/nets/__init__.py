"""Networks layer: the set embeddings (SEMP, CNNMP, LSTM, SA), actor and critic, and populations."""

from fwflock.nets import lstm, sa, semp  # noqa: F401  (registers the built-in embeddings)
from fwflock.nets.actor_critic import Actor, Critic, FlockNet, parameter_count
from fwflock.nets.base import EMBEDDINGS, Embedding, build_embedding, register_embedding
from fwflock.nets.normalize import ObsNormalizer
from fwflock.nets.population import Population

__all__ = [
    "EMBEDDINGS",
    "Actor",
    "Critic",
    "Embedding",
    "FlockNet",
    "ObsNormalizer",
    "Population",
    "build_embedding",
    "parameter_count",
    "register_embedding",
]
