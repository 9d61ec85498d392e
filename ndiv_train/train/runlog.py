"""Training logs: a CSV file (metrics.csv) and a rich progress bar with the current losses.

CSV rather than TensorBoard event files because every tool reads it (pandas, a spreadsheet, gnuplot,
the evaluation code) with no extra dependency, it diffs, and an exact resume can cut it back to the
resumed step, so a resumed run's log equals an uninterrupted one's (event files would hold the
abandoned steps twice). `tensorboard` users can convert it in a few lines.
"""
from __future__ import annotations

import csv
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

COLUMNS = ("step", "stage", "time_s", "ae", "d", "g", "ndiv", "ms", "rec", "kl", "f")


class CsvLog:
    """Appends one row per logged step; on resume, rows after the resumed step are dropped first."""

    def __init__(self, path: Path, resume_step: int | None):
        self.path = Path(path)
        kept = []
        if resume_step is not None and self.path.exists():
            with open(self.path, newline="") as handle:
                kept = [r for r in csv.DictReader(handle) if int(r["step"]) <= resume_step]
        self.handle = open(self.path, "w", newline="")
        self.writer = csv.DictWriter(self.handle, fieldnames=COLUMNS)
        self.writer.writeheader()
        self.writer.writerows(kept)
        self.handle.flush()

    def write(self, step: int, stage: str, time_s: float, values: dict) -> None:
        row = {"step": step, "stage": stage, "time_s": f"{time_s:.3f}"}
        row |= {k: f"{float(v):.6g}" for k, v in values.items() if k in COLUMNS}
        self.writer.writerow(row)
        self.handle.flush()

    def close(self) -> None:
        self.handle.close()


def read_log(path: Path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def progress_bar(enabled: bool) -> Progress:
    """A rich bar on stderr: stage, steps, elapsed, remaining, and the latest losses."""
    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        TimeRemainingColumn(), TextColumn("{task.fields[losses]}"),
        console=Console(stderr=True), disable=not enabled, transient=False,
    )


def format_losses(values: dict) -> str:
    return " ".join(f"{k}={float(v):.4f}" for k, v in values.items())
