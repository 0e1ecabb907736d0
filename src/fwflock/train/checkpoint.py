"""Checkpoints as safetensors files (never pickle): nested state flattened to tensors + JSON metadata.

Written atomically: to a temporary file in the same folder, flushed to disk, then renamed into
place, so a crash at any moment leaves either the old or the new file, never a torn one. The file it
replaces is kept as ``<name>.prev.safetensors`` (:func:`previous`) until the next save, so a resume
can fall back to it when the newest one is lost or damaged.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

_SEP = "/"
_META = "__fwflock__"
_DIGEST = "__blake2b__"


def digest(tensors: dict[str, torch.Tensor]) -> str:
    """A BLAKE2b digest of every tensor's name, dtype, shape and bytes: safetensors has no checksum
    of its own, so a flipped byte in the data would otherwise load as a different run."""
    h = hashlib.blake2b(digest_size=16)
    for k in sorted(tensors):
        t = tensors[k].detach().cpu().contiguous()
        h.update(f"{k}|{t.dtype}|{tuple(t.shape)}|".encode())
        if t.numel():
            h.update(t.view(-1).view(torch.uint8).numpy())
    return h.hexdigest()


class CheckpointError(Exception):
    """A checkpoint is missing, unreadable, or does not match the run. The message is one line."""


def _flatten(obj: Any, prefix: str, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    if isinstance(obj, torch.Tensor):
        tensors[prefix] = obj.detach().cpu().contiguous().clone()
    elif isinstance(obj, dict):
        if not obj:
            meta[prefix] = {}
        for k, v in obj.items():
            key = str(k)
            if _SEP in key:
                raise ValueError(f"checkpoint keys may not contain {_SEP!r}: {key!r}")
            _flatten(v, f"{prefix}{_SEP}{key}" if prefix else key, tensors, meta)
    else:
        meta[prefix] = obj


def _insert(root: dict, path: str, value: Any) -> None:
    parts = path.split(_SEP)
    node = root
    for part in parts[:-1]:
        key = int(part) if part.isdigit() else part
        node = node.setdefault(key, {})
    last = parts[-1]
    node[int(last) if last.isdigit() else last] = value


def previous(path: str | Path) -> Path:
    """Where the checkpoint before ``path`` is kept: ``checkpoint.safetensors`` -> ``checkpoint.prev.safetensors``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def pause_hook() -> None:
    """Called once the new checkpoint is on disk, before it is renamed into place. It sleeps
    ``$FWFLOCK_CHECKPOINT_PAUSE`` seconds when that is set (a testing hook: the fault-injection tests
    kill a writer at that moment), and does nothing otherwise."""
    pause = os.environ.get("FWFLOCK_CHECKPOINT_PAUSE")
    if pause:
        import time

        time.sleep(float(pause))


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` (nested dicts of tensors and JSON values) to ``path`` atomically, keeping the
    file it replaces as :func:`previous`."""
    path = Path(path)
    tensors: dict[str, torch.Tensor] = {}
    meta: dict[str, Any] = {}
    _flatten(state, "", tensors, meta)
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata={_META: json.dumps(meta), _DIGEST: digest(tensors)})
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    pause_hook()
    if path.exists():
        os.replace(path, previous(path))  # the last good one stays until this one is in place
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: missing, truncated or corrupt file, or not an fwflock checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        tensors = load_file(str(path))
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            header = fh.metadata() or {}
        raw = header.get(_META)
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(
            f"checkpoint {path} is unreadable (truncated or corrupt): {str(e).splitlines()[0]}"
        ) from e
    if raw is None:
        raise CheckpointError(f"{path} is a safetensors file but not an fwflock checkpoint")
    if _DIGEST in header and header[_DIGEST] != digest(tensors):
        raise CheckpointError(f"checkpoint {path} is corrupt: its data does not match the digest written with it")
    for k, v in tensors.items():  # the networks and their optimizers: NaN there would train on silently
        if "learner" in k.split(_SEP) and v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise CheckpointError(f"checkpoint {path} holds non-finite values in {k}")
    root: dict[str, Any] = {}
    for k, v in json.loads(raw).items():
        _insert(root, k, v)
    for k, v in tensors.items():
        _insert(root, k, v)
    return root
