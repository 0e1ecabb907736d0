"""Output files and folders that never clobber anyone's work.

A command writes only the files it names. Before any work it *claims* each output:

- a file or folder that does not exist yet is free;
- an existing one is reused only when the same command wrote it before, as recorded in the small
  manifest ``.fwflock-outputs.json`` of its folder, or with ``--force``;
- an output that is one of the command's own inputs is refused.

Writes go through a temporary file in the same folder and an atomic rename (:func:`write_text`,
:func:`replace_with`), so a crash leaves the old file or the new one, never half of one. Folders
are made only when the first file is written, so a command that fails early leaves nothing behind.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path

from fwflock.config import ConfigError

MANIFEST = ".fwflock-outputs.json"
"""Per folder: which fwflock command wrote which of its files (``{"files": {name: command}}``)."""


def _manifest(folder: Path) -> dict[str, str]:
    try:
        doc = json.loads((folder / MANIFEST).read_text())
        files = doc.get("files", {})
        return {str(k): str(v) for k, v in files.items()} if isinstance(files, dict) else {}
    except (OSError, ValueError, AttributeError):
        return {}


def written_by(path: Path) -> str | None:
    """The command that wrote ``path``, per its folder's manifest (None: not one of ours)."""
    return _manifest(path.parent).get(path.name)


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _writable_parent(path: Path, flag: str) -> None:
    """The nearest existing folder above ``path`` must let us create it; a temporary file tries it
    (nothing is left behind)."""
    import tempfile

    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{flag} {path} cannot be written ({parent} is a file, not a folder)")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise ConfigError(f"{flag} {path} cannot be written ({e.strerror or e} in {parent})") from None


def writable_folder(path: str | Path, flag: str) -> Path:
    """A folder that exists or could be made, and written to (checked, nothing created)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{flag} {path} cannot be written as a folder: it is a file")
    _writable_parent(path / "x", flag)
    return path


def claim_file(path: str | Path, flag: str, command: str, force: bool = False, inputs: Iterable[Path] = ()) -> Path:
    """An output file that ``command`` may write (see the module docstring); else one line, exit 2."""
    path = Path(path)
    for given in inputs:
        if _same(path, Path(given)):
            raise ConfigError(f"{flag} {path} is one of this command's inputs: give another path")
    if path.is_dir():
        raise ConfigError(f"{flag} {path} cannot be written: it is a folder; give a file path")
    if path.exists() and not force and written_by(path) != command:
        raise ConfigError(
            f"{flag} {path} exists and was not written by fwflock {command}: give --force to overwrite it, or "
            "another path"
        )
    _writable_parent(path, flag)
    return path


def claim_folder(path: str | Path, flag: str, command: str, force: bool = False) -> Path:
    """An output folder that ``command`` may write into: new, empty, its own from before, or ``--force``."""
    path = writable_folder(path, flag)
    if path.is_dir() and not force:
        ours = _manifest(path)
        others = [p.name for p in path.iterdir() if p.name != MANIFEST and ours.get(p.name) != command]
        if others:
            raise ConfigError(
                f"{flag} {path} holds files fwflock {command} did not write ({', '.join(sorted(others)[:3])}"
                f"{', ...' if len(others) > 3 else ''}): give --force, or a new folder"
            )
    return path


def _record(path: Path, command: str) -> None:
    files = _manifest(path.parent)
    if files.get(path.name) == command:
        return
    files[path.name] = command
    tmp = path.parent / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps({"files": dict(sorted(files.items()))}, indent=1) + "\n")
    os.replace(tmp, path.parent / MANIFEST)


def replace_with(path: str | Path, command: str, write: Callable[[Path], None]) -> Path:
    """Write ``path`` through ``write(tmp)`` into a temporary file beside it, then rename it into place
    and record it in the folder's manifest as ``command``'s."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _record(path, command)
    return path


def write_text(path: str | Path, text: str, command: str) -> Path:
    """:func:`replace_with` for text."""
    return replace_with(path, command, lambda tmp: tmp.write_text(text))


def _listing(folder: Path) -> dict[str, int]:
    if not folder.is_dir():
        return {}
    return {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.name != MANIFEST}


class Outputs:
    """The outputs of one command run: claimed before any work, then recorded in their folders'
    manifests when it succeeds, or taken back when it fails (what it created is removed)."""

    def __init__(self, command: str, force: bool = False) -> None:
        self.command, self.force = command, force
        self.folders: list[tuple[Path, bool, dict[str, int]]] = []  # (path, existed, listing before)
        self.files: list[tuple[Path, bool, int | None]] = []  # (path, existed, mtime before)

    def folder(self, path: str | Path, flag: str) -> Path:
        path = claim_folder(path, flag, self.command, self.force)
        self.folders.append((path, path.exists(), _listing(path)))
        return path

    def file(self, path: str | Path, flag: str, inputs: Iterable[Path] = ()) -> Path:
        path = claim_file(path, flag, self.command, self.force, inputs)
        self.files.append((path, path.exists(), path.stat().st_mtime_ns if path.exists() else None))
        return path

    def commit(self) -> None:
        """Record every file the command wrote as its own."""
        for path, _, before in self.folders:
            for name, mtime in _listing(path).items():
                if before.get(name) != mtime:
                    _record(path / name, self.command)
        for path, _, mtime in self.files:
            if path.exists() and path.stat().st_mtime_ns != mtime:
                _record(path, self.command)

    def rollback(self) -> None:
        """Remove what the failed command created: new folders whole, new files in old folders."""
        import shutil

        for path, existed, before in self.folders:
            if not existed:
                shutil.rmtree(path, ignore_errors=True)
                continue
            for p in path.iterdir() if path.is_dir() else ():
                if p.name not in before and p.name != MANIFEST:
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        for path, existed, _ in self.files:
            if not existed:
                path.unlink(missing_ok=True)


__all__ = [
    "MANIFEST", "Outputs", "claim_file", "claim_folder", "replace_with", "writable_folder", "write_text", "written_by",
]  # fmt: skip
