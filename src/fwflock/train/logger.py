"""Per-run logs: TensorBoard scalars and a CSV with the same values, resumable."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any

CSV_NAME = "metrics.csv"


class RunLogger:
    """Writes ``metrics.csv`` and TensorBoard events into ``folder``, one row per logged episode.

    On resume (``start_episode > 0``) rows and events past ``start_episode`` (written after the last
    checkpoint by a run that was then killed) are dropped, so the logs match the resumed run.
    """

    def __init__(self, folder: str | Path, start_episode: int, config: dict[str, Any]) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.folder / CSV_NAME
        self.fields: list[str] | None = None
        self._rows: list[dict[str, str]] = []
        if start_episode > 0 and self.csv_path.exists():
            text = self.csv_path.read_text()
            if text and not text.endswith("\n"):  # a row torn by a kill mid-write: never part of a checkpoint
                text = text[: text.rfind("\n") + 1]
            reader = csv.DictReader(io.StringIO(text, newline=""))
            self.fields = reader.fieldnames
            self._rows = [r for r in reader if int(r["episode"]) <= start_episode]
            self._rewrite()
        elif self.csv_path.exists():
            self.csv_path.unlink()
        self.tb = SummaryWriter(str(self.folder), purge_step=start_episode if start_episode > 0 else None)
        if start_episode == 0:
            table = "| key | value |\n|---|---|\n" + "\n".join(
                f"| {k}.{kk} | {vv} |" for k, v in config.items() if isinstance(v, dict) for kk, vv in v.items()
            )
            self.tb.add_text("hyperparameters", table)
            tmp = self.folder / ".config.json.tmp"
            tmp.write_text(json.dumps(config, indent=2))
            os.replace(tmp, self.folder / "config.json")

    def _rewrite(self) -> None:
        tmp = self.csv_path.with_name(f".{CSV_NAME}.tmp")
        with open(tmp, "w", newline="") as fh:
            if self.fields:
                w = csv.DictWriter(fh, fieldnames=self.fields)
                w.writeheader()
                w.writerows(self._rows)
        os.replace(tmp, self.csv_path)

    def log(self, episode: int, values: dict[str, float]) -> None:
        """Append one row (CSV) and one point per scalar (TensorBoard) at ``episode``."""
        row = {"episode": episode, **values}
        if self.fields is None:
            self.fields = list(row)
            with open(self.csv_path, "w", newline="") as fh:
                csv.DictWriter(fh, fieldnames=self.fields).writeheader()
        with open(self.csv_path, "a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=self.fields).writerow({k: row.get(k, "") for k in self.fields})
        for k, v in values.items():
            if "/" in k and not (isinstance(v, float) and math.isnan(v)):
                self.tb.add_scalar(k, v, episode)
        self.tb.flush()

    def close(self) -> None:
        self.tb.close()
