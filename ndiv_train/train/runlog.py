"""Training logs: metrics.csv, TensorBoard event files with the same scalars, and a rich progress bar.

Both logs get every logged step. The CSV is for plain tools (pandas, a spreadsheet, gnuplot, the
evaluation code): it diffs, and a resume cuts it back to the resumed step, so a resumed run's CSV
equals an uninterrupted one's. The event files (`tensorboard --logdir runs/`) are written with
`purge_step` on resume, so TensorBoard hides the abandoned steps of an interrupted run the same way.
Scalars are named `losses/NAME` (the CSV's loss columns) and `charts/time_s`.
"""
from __future__ import annotations

import csv
import os
import socket
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

COLUMNS = ("step", "stage", "time_s", "ae", "d", "g", "ndiv", "ms", "rec", "kl", "f", "ae_state", "f_enc")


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


class EventLog:
    """TensorBoard event files in the run folder: tensorboard's own Event protos and record writer.

    Not torch.utils.tensorboard: it imports TensorFlow whenever TensorFlow is installed (18 s and a
    banner here), where these two modules are plain protobuf and Python.
    """

    def __init__(self, run_dir: Path, resume_step: int | None):
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog
        from tensorboard.compat.proto.summary_pb2 import Summary
        from tensorboard.summary.writer.record_writer import RecordWriter

        self.Event, self.Summary = Event, Summary
        name = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{os.getpid()}"
        self.handle = open(Path(run_dir) / name, "ab")
        self.records = RecordWriter(self.handle)
        self._write(Event(wall_time=time.time(), file_version="brain.Event:2"))
        if resume_step is not None:  # TensorBoard hides what an interrupted run logged after its checkpoint
            self._write(Event(wall_time=time.time(), step=resume_step + 1,
                              session_log=SessionLog(status=SessionLog.START)))

    def _write(self, event) -> None:
        self.records.write(event.SerializeToString())
        self.handle.flush()

    def write(self, step: int, stage: str, time_s: float, values: dict) -> None:
        scalars = [(f"losses/{k}", float(v)) for k, v in values.items() if k in COLUMNS] + [("charts/time_s", time_s)]
        summary = self.Summary(value=[self.Summary.Value(tag=tag, simple_value=v) for tag, v in scalars])
        self._write(self.Event(wall_time=time.time(), step=step, summary=summary))

    def close(self) -> None:
        self.handle.close()


class RunLog:
    """metrics.csv and the event files, written together."""

    def __init__(self, run_dir: Path, resume_step: int | None):
        self.logs = (CsvLog(Path(run_dir) / "metrics.csv", resume_step), EventLog(Path(run_dir), resume_step))

    def write(self, step: int, stage: str, time_s: float, values: dict) -> None:
        for log in self.logs:
            log.write(step, stage, time_s, values)

    def close(self) -> None:
        for log in self.logs:
            log.close()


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
