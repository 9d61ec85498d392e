"""ndiv-data: generate, inspect, validate and preview ndiv datasets."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from ndiv_cli.common import console, new_app, progress_bar, run

app = new_app("Simulate manipulation tasks and write, inspect, validate and preview ndiv datasets.", "ndiv-data")


@app.command("generate")
def generate_command(
    task: str = typer.Argument(..., help="Task name (see `ndiv-data tasks`)."),
    n: int = typer.Option(600, help="Samples in sparse.h5 (spread over the training states)."),
    dense_n: int = typer.Option(10_000, help="Ground-truth samples per held-out state in dense.h5."),
    dense: bool = typer.Option(True, "--dense/--no-dense", help="Also write dense.h5."),
    states: Optional[int] = typer.Option(None, help="Training states (multi-state tasks; default: the task's)."),
    test_states: Optional[int] = typer.Option(None, help="Held-out states in dense.h5 (multi-state tasks)."),
    seed: int = typer.Option(0, help="Seed: the same seed gives the same files."),
    out: Optional[Path] = typer.Option(None, help="Output folder (default: data/TASK)."),
    image_size: int = typer.Option(64, help="Image side in pixels (16-128)."),
    device: str = typer.Option("cpu", help="Warp device: cpu or cuda."),
    workers: int = typer.Option(1, help="Worker processes (the files do not depend on it)."),
    shard: Optional[str] = typer.Option(None, help="K/N: write only shard K of N (0-based) as shard files, "
                                                   "for `ndiv-data merge` (docs/scaling.md)."),
    seen_states: int = typer.Option(0, help="K > 0: also OUT/dense_seen.h5, dense rows of the first K training "
                                            "states (the seen-states evaluation; multi-state tasks)."),
    cells: Optional[str] = typer.Option(None, help="Rope and roller: the hidden cells are `shared` by every state "
                                                   "(default) or drawn `per_state` (specs/tasks.md)."),
    image_states: int = typer.Option(0, help="K > 0: K more states in sparse.h5 with images and no rows, for "
                                             "the encoders (a render each; multi-state tasks)."),
) -> None:
    """Write OUT/sparse.h5 and OUT/dense.h5 (with JSON sidecars) for TASK."""
    from ndiv_data.generate import GenerateRequest, generate, seen_states_note
    from ndiv_data.io.shards import parse_shard
    from ndiv_data.sim.warp_setup import warp_device
    from ndiv_data.tasks import task_overrides

    overrides = task_overrides(task, cells)
    req = GenerateRequest(task=task, out=out or Path("data") / task, n=n, dense_n=dense_n, dense=dense,
                          states=states, test_states=test_states, seed=seed, image_size=image_size,
                          device=device, workers=workers, shard=parse_shard(shard), seen_states=seen_states,
                          image_states=image_states, task_overrides=overrides)
    warp_device(device)
    req.check()
    note = seen_states_note(req)
    if note:
        console.print(note)
    with progress_bar() as bar:
        def factory(kind, total):
            tid = bar.add_task(f"{task} {kind}", total=total)
            return lambda rows: bar.advance(tid, rows)

        paths = generate(req, factory)
    for path in paths:
        console.print(f"wrote {path}")


@app.command()
def merge(
    shards: list[Path] = typer.Argument(..., help="Shard files, or folders holding them (from generate --shard)."),
    out: Path = typer.Option(..., help="Output folder for sparse.h5 and dense.h5."),
) -> None:
    """Join the shards of one generate request into the files a single run would write (byte-identical)."""
    from ndiv_data.merge import merge_shards

    for path in merge_shards(shards, out):
        console.print(f"wrote {path}")


@app.command("tasks")
def list_tasks() -> None:
    """List the tasks: the built-in ones and those registered by installed packages (entry points `ndiv.tasks`)."""
    from ndiv_data.tasks import task_class, task_names

    for name in task_names():
        task = task_class(name)
        print(f"{name:8s} {task.summary}  actions: {', '.join(task.action_names)}")


@app.command()
def info(path: Path = typer.Argument(..., help="A sparse.h5 or dense.h5 file.")) -> None:
    """Print a readable summary of a dataset file."""
    from ndiv_data.summary import summary_lines

    print("\n".join(summary_lines(path)))


@app.command()
def validate(path: Path = typer.Argument(..., help="A sparse.h5 or dense.h5 file.")) -> None:
    """Check schema, shapes, dtypes and checksums: exit 0 when valid, 1 with the reason when not."""
    from ndiv_data.errors import DatasetError
    from ndiv_data.io.verify import verify

    try:
        info, carded = verify(path)
    except DatasetError as exc:
        print(f"invalid: {exc}", file=sys.stderr)
        raise typer.Exit(1)
    print(f"valid: {path} ({info.kind}, task {info.task}, {info.num_samples} samples, {info.num_states} states, "
          f"schema {info.schema_version}, sha256 matches the sidecar{' and the card' if carded else ''})")


@app.command()
def card(
    path: Path = typer.Argument(..., help="A dataset folder, or a file in it."),
    export: bool = typer.Option(True, "--export/--no-export",
                                help="First write FOLDER/parquet when it is absent or stale, for the RecordSets."),
) -> None:
    """Write the folder's Croissant 1.1 card (croissant.json): metadata, each file with its sha256, and
    RecordSets over the folder's Parquet export."""
    from ndiv_data.export.croissant import write_card

    console.print(f"wrote {write_card(path, export=export)}")


@app.command("export")
def export_command(
    path: Path = typer.Argument(..., help="A dataset folder (every .h5 file in it), or one dataset file."),
    to: str = typer.Option(..., "--to", help="parquet (Hugging Face-ready) or lerobot (LeRobotDataset v3)."),
    out: Optional[Path] = typer.Option(None, help="Output folder (default: FOLDER/parquet or FOLDER/lerobot)."),
) -> None:
    """Export dataset files to Parquet for Hugging Face `datasets`, or to LeRobot's dataset layout (docs/exporting.md)."""
    from ndiv_data.export import export

    console.print(f"wrote {export(path, to, out)}")


@app.command()
def preview(
    path: Path = typer.Argument(..., help="A sparse.h5 or dense.h5 file."),
    out: Optional[Path] = typer.Option(None, help="PNG to write (default: beside PATH, NAME_preview.png)."),
    max_states: int = typer.Option(4, help="State images to show."),
) -> None:
    """Draw state images with actions as arrows, and scatters of actions and outcomes (PNG)."""
    from ndiv_data.preview import write_preview

    target = out or path.with_name(f"{path.stem}_preview.png")
    write_preview(path, target, max_states=max_states)
    console.print(f"wrote {target}")


def main() -> None:
    sys.exit(run(app, "ndiv-data"))


if __name__ == "__main__":
    main()
