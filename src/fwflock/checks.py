"""Shared validators for command-line values: each states its accepted range in its error.

They are argparse ``type=`` callables, so a bad value stops the command with one line that names
the option and the range (``fwflock train: error: argument --seed: must be an integer in [0, 2^63)
(got -1)``) and exit code 2, before any work. The Python API uses :func:`check_seed` for the same rule.
"""

from __future__ import annotations

import argparse
import numbers
import re
from collections.abc import Callable

SEED_MAX = 2**63
"""Seeds are integers in [0, 2^63): what ``torch.Generator.manual_seed`` and numpy accept alike."""

DEVICE = re.compile(r"cpu|cuda(:\d{1,2})?|mps")
"""Torch devices a command may be asked to use."""


def _integer(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer (got {text!r})") from None


def seed(text: str) -> int:
    """An argparse type: a seed in [0, 2^63)."""
    value = _integer(text)
    if not 0 <= value < SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2^63) (got {text})")
    return value


def check_seed(value: object, name: str = "seed") -> int:
    """``value`` as a seed in [0, 2^63), or a ValueError that names ``name`` and the range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= int(value) < SEED_MAX:
        raise ValueError(f"{name} must be an integer in [0, 2^63) (got {value!r})")
    return int(value)


def integer(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi] (no upper bound when ``hi`` is None)."""

    def parse(text: str) -> int:
        value = _integer(text)
        if value < lo or (hi is not None and value > hi):
            bounds = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"must be an integer {bounds} (got {text})")
        return value

    parse.__name__ = "integer"  # argparse names the type in some errors
    return parse


def number(lo: float, hi: float, lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi] (or (lo, hi] with ``lo_open``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
        ok = (value > lo if lo_open else value >= lo) and value <= hi
        if not ok:  # NaN fails both comparisons
            raise argparse.ArgumentTypeError(f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}] (got {text})")
        return value

    parse.__name__ = "number"
    return parse


def device(text: str) -> str:
    """An argparse type: ``cpu``, ``cuda``, ``cuda:N`` or ``mps``."""
    if not DEVICE.fullmatch(text):
        raise argparse.ArgumentTypeError(f"must be cpu, cuda, cuda:N or mps (got {text!r})")
    return text


def ray_address(text: str) -> str:
    """An argparse type: ``local``, ``auto``, or a Ray cluster's ``[ray://]host:port``."""
    if text in ("local", "auto"):
        return text
    host, sep, port = text.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(
            f"must be local, auto or [ray://]host:port with port in 1..65535 (got {text!r})"
        )
    return text


def ray_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast, in one line, when nothing answers at a Ray ``host:port`` (``ray.init`` would retry for
    minutes). ``local`` and ``auto`` are not checked."""
    import socket

    from fwflock.config import ConfigError

    if address in ("local", "auto"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except (OSError, ValueError) as e:
        why = "timed out" if isinstance(e, TimeoutError) else (getattr(e, "strerror", None) or str(e))
        raise ConfigError(
            f"--ray {address}: no Ray cluster answers there ({why}, after at most {timeout:g} s)"
        ) from None


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable``), or None where unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def memory(needed: int, what: str) -> None:
    """Refuse, in one line, work whose memory estimate ``needed`` exceeds what is available."""
    from fwflock.config import ConfigError

    free = available_memory()
    if free is not None and needed > free:
        raise ConfigError(f"{what} needs about {needed / 2**30:.1f} GiB of memory; {free / 2**30:.1f} GiB is available")


THREADS = integer(1, 256)
"""Torch threads: 1 to 256."""

__all__ = ["SEED_MAX", "THREADS", "check_seed", "device", "integer", "number", "ray_address", "ray_reachable", "seed"]
