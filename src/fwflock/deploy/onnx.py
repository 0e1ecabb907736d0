"""Export the actor to ONNX and run it with ONNX Runtime (``pip install 'fwflock[onnx]'``).

The exported graph takes one follower's padded observation, as in training: ``s_e [B, 9]``,
``s_o [B, J, 5]`` and ``mask [B, J]`` (bool), where J = N - 1 is fixed at export time (the other
followers beyond those present are padding, ignored through the mask) and the batch B is dynamic.
It returns ``action [B, 2]`` = (a_r [rad], a_v [m/s]).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import torch
from torch import Tensor, nn

from fwflock.config import ConfigError


def _need(module: str) -> None:
    try:
        __import__(module)
    except ImportError as e:
        raise ConfigError(f"ONNX export and inference need {module}: pip install 'fwflock[onnx]'") from e


def export_onnx(actor: nn.Module, path: str | Path, others: int = 9) -> Path:
    """Write ``actor`` as an ONNX graph with a dynamic batch and ``others`` padded neighbour rows."""
    _need("onnxscript")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    actor = actor.eval()
    example = (torch.zeros(2, 9), torch.zeros(2, others, 5), torch.ones(2, others, dtype=torch.bool))
    batch = torch.export.Dim("batch", min=1, max=1 << 16)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            actor,
            example,
            str(path),
            dynamo=True,
            input_names=["s_e", "s_o", "mask"],
            output_names=["action"],
            dynamic_shapes={"s_e": {0: batch}, "s_o": {0: batch}, "mask": {0: batch}},
            verbose=False,
        )
    return path


class OnnxActor:
    """An exported actor on ONNX Runtime, called like the PyTorch actor (tensors in, tensor out).

    Observations with fewer neighbour rows than the graph's J are padded; leading batch
    dimensions (e.g. ``[B, N, ...]`` for every follower of a flock) are flattened and restored.
    """

    def __init__(self, path: str | Path) -> None:
        _need("onnxruntime")
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.others = int(self.session.get_inputs()[1].shape[1])

    def __call__(self, s_e: Tensor, s_o: Tensor, mask: Tensor) -> Tensor:
        lead = s_e.shape[:-1]
        j = s_o.shape[-2]
        if j > self.others:
            raise ConfigError(f"this ONNX actor takes at most {self.others} other followers (got {j})")
        m = math.prod(lead)  # explicit: with J = 0 a -1 would be ambiguous
        s_e, s_o, mask = s_e.reshape(m, 9), s_o.reshape(m, j, 5), mask.reshape(m, j)
        if j < self.others:
            s_o = torch.nn.functional.pad(s_o, (0, 0, 0, self.others - j))
            mask = torch.nn.functional.pad(mask, (0, self.others - j))
        feed = {
            "s_e": s_e.detach().float().cpu().numpy(),
            "s_o": s_o.detach().float().cpu().numpy(),
            "mask": mask.cpu().numpy(),
        }
        out = self.session.run(None, feed)[0]
        return torch.from_numpy(out).reshape(*lead, 2)


def parity(actor: nn.Module, path: str | Path, others: int = 9, samples: int = 256, seed: int = 0) -> float:
    """The largest ``|onnx - torch|`` of the actor exported at ``path`` over ``samples`` random padded
    observations with ``others`` rows, at the scale of real ones (metres, radians, m/s)."""
    gen = torch.Generator().manual_seed(seed)
    s_e = torch.randn(samples, 9, generator=gen) * 50
    s_o = torch.randn(samples, others, 5, generator=gen) * 50
    mask = torch.rand(samples, others, generator=gen) > 0.4
    with torch.no_grad():
        ref = actor(s_e, s_o, mask)
    return float((OnnxActor(path)(s_e, s_o, mask) - ref).abs().max())
