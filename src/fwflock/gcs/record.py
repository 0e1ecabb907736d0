"""The station's flight recorder: every flight appended to disk as it flies, so a killed server loses nothing.

``Recorder(DIR)`` writes one folder per flight (the first, then one per reset): ``DIR/flight-001/``,
``DIR/flight-002/``, ... Each holds ``trajectory.csv`` in the squad test's format
(:meth:`fwflock.eval.rollout.Flight.write_csv`), appended and flushed one decision step at a time,
and, once the flight ends (a reset or the server's shutdown), ``summary.json``. A step's rows are
written once the step is final, which is when the next one starts: a join or a leave between two
steps shows in the step before it, as in the download. After ``kill -9`` the file is readable up to
the step before the last one flown.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from fwflock.eval.rollout import CSV_HEADER


class Recorder:
    """Appends the flights of one station to ``folder`` (created; it must be new or empty)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.count = 0
        self.fh = None
        self.current: Path | None = None

    def start(self) -> Path:
        """Open the next flight's folder and its ``trajectory.csv`` (never an existing one)."""
        self.close()
        self.count += 1
        self.current = self.folder / f"flight-{self.count:03d}"
        self.current.mkdir()
        self.fh = open(self.current / "trajectory.csv", "x", newline="")  # noqa: SIM115 (held open while flying)
        self.write(CSV_HEADER)
        return self.current

    def write(self, text: str) -> None:
        """Append rows and flush them to the OS, so that they outlive the process."""
        if self.fh is not None:
            self.fh.write(text)
            self.fh.flush()

    def finish(self, last_rows: str, summary: dict[str, Any]) -> None:
        """End the current flight: its last step's rows, then ``summary.json`` (written whole, then renamed)."""
        if self.fh is None or self.current is None:
            return
        self.write(last_rows)
        self.close()
        tmp = self.current / "summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        os.replace(tmp, self.current / "summary.json")

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None


__all__ = ["Recorder"]
