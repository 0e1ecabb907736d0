"""Training layer: the replay memory and PS-CACER (Algorithm 1), single runs and populations."""

from fwflock.train.cacer import Learner, losses, td_errors
from fwflock.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from fwflock.train.replay import Batch, ReplayBuffer
from fwflock.train.trainer import PRESETS, Preset, Settings, Trainer, TrainingError, sigma_at

__all__ = [
    "PRESETS",
    "Batch",
    "CheckpointError",
    "Learner",
    "Preset",
    "ReplayBuffer",
    "Settings",
    "Trainer",
    "TrainingError",
    "load_checkpoint",
    "losses",
    "save_checkpoint",
    "sigma_at",
    "td_errors",
]
