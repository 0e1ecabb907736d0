"""MAVLink 2 signing keys, as ``fwflock sitl`` and ``fwflock follow`` read them (``--signing-key``)."""

from __future__ import annotations

from pathlib import Path

from fwflock.config import ConfigError

KEY_BYTES = 32
"""A MAVLink 2 signing key is 32 bytes (pymavlink's ``setup_signing``)."""


def load_signing_key(path: str | Path) -> bytes:
    """The key in ``path``: exactly 32 raw bytes, or 64 hex digits (whitespace around them ignored),
    else a one-line ConfigError."""
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise ConfigError(f"--signing-key {path}: cannot be read ({e.strerror or e})") from None
    if len(raw) == KEY_BYTES:
        return raw
    try:
        key = bytes.fromhex(raw.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise ConfigError(f"--signing-key {path}: a key is exactly 32 bytes or 64 hex digits (got {len(raw)} bytes)")
    return key


__all__ = ["KEY_BYTES", "load_signing_key"]
