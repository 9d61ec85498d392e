"""ndiv-train: fit the state autoencoder, the ndiv cGAN (or a baseline) and the forward dynamics; sample."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

from ndiv_data.errors import NdivError
from ndiv_cli.common import console, new_app, run
from ndiv_train.plan.propose import FLOOR, SEPARATION

app = new_app("Train ndiv models on a sparse.h5 dataset and sample actions from trained runs.", "ndiv-train")


@app.command("fit")
def fit_command(
    data: Optional[Path] = typer.Option(None, help="Training file (default: the one data/*/sparse.h5)."),
    method: Optional[str] = typer.Option(None, help="ndiv | gan | vae | msgan (default: ndiv, or the config file's)."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default: runs/TASK-METHOD-sSEED)."),
    preset: Optional[str] = typer.Option(None, help="TASK/ROW, ROW or none (default: the training file's task "
                                                    "and the method's row, when one ships: ndiv_train/presets/)."),
    config: Optional[Path] = typer.Option(None, help="A .json or .toml file of config fields (over the preset)."),
    seed: Optional[int] = typer.Option(None, help="Seed of initialisation, batches and latents."),
    steps: Optional[int] = typer.Option(None, help="Stage-2 steps (generative model and dynamics)."),
    ae_steps: Optional[int] = typer.Option(None, help="Stage-1 steps (state autoencoder)."),
    device: Optional[str] = typer.Option(None, help="cpu or cuda."),
    f_from: Optional[Path] = typer.Option(None, "--f-from", help="A finished run of the same data and seed whose "
                                          "forward model F this run takes instead of training one (f_from)."),
    set_: List[str] = typer.Option([], "--set", help="Any config field, NAME=VALUE (repeatable)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last checkpoint."),
    nproc: int = typer.Option(1, help="Local DDP processes (gloo on cpu, nccl on cuda)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Train a run; checkpoints, config.json, metrics.csv and TensorBoard events go to the run folder.

    A new run starts from the preset of its task and method (the measured settings of docs/results.md);
    --config, the options and --set override its fields, --preset none starts from the defaults.
    """
    from ndiv_train.train.config import load_config_file, parse_assignments
    from ndiv_train.train.fit import fit
    from ndiv_train.train.runs import image_states_note, plan_run, preset_line

    values = load_config_file(config) if config else {}
    options = {"method": method, "seed": seed, "steps": steps, "ae_steps": ae_steps, "device": device,
               "f_from": str(f_from.resolve()) if f_from else None}
    values |= {k: v for k, v in options.items() if v is not None} | parse_assignments(set_)
    plan = plan_run(data, out, resume, values, source=str(config) if config else "options", preset=preset)
    talk = os.environ.get("RANK", "0") == "0"  # under torchrun only rank 0 speaks
    if talk:
        if not resume:
            console.print(preset_line(plan))
            note = image_states_note(plan)
            if note:
                console.print(note)
        console.print(f"{'resuming' if resume else 'training'} {plan.cfg.method} on {plan.data_path} -> {plan.run_dir}")
    result = fit(plan, nproc=nproc, progress=not quiet)
    if not talk:
        return
    if result.steps == 0:
        console.print(f"{plan.run_dir} had already finished its {plan.cfg.total_steps} steps (raise --steps to go on)")
    console.print(f"done: {result.steps} steps in {result.seconds:.1f} s; run in {plan.run_dir} "
                  f"(last checkpoint {result.checkpoint})")


@app.command("sample")
def sample_command(
    run_dir: Path = typer.Option(..., "--run", help="A run folder written by `ndiv-train fit`."),
    out: Path = typer.Option(Path("samples.h5"), help="The samples file to write."),
    n: int = typer.Option(10_000, help="Samples per state."),
    data: Optional[Path] = typer.Option(None, help="File whose states to use (default: the run's training file)."),
    states: Optional[str] = typer.Option(None, help="Rows of that file's states table, e.g. 0,2,5 or 0-3."),
    seed: int = typer.Option(0, help="Seed of the latents."),
    images: bool = typer.Option(False, "--images", help="Also write predicted next images (conv runs)."),
    device: str = typer.Option("cpu", help="cpu or cuda."),
) -> None:
    """Sample actions (physical units) and predicted next states per state into an HDF5 file."""
    from ndiv_train.sample.samples_h5 import sample_to_file

    path = sample_to_file(run_dir, out, n, data=data, states=states, seed=seed, images=images, device=device)
    console.print(f"wrote {path}")


@app.command("evaluate")
def evaluate_command(
    run_dir: Path = typer.Option(..., "--run", help="A run folder written by `ndiv-train fit`."),
    dense: Path = typer.Option(..., help="The ground truth: dense.h5 (held-out states) or dense_seen.h5 (training states)."),
    out: Optional[Path] = typer.Option(None, help="eval.json to write (default: RUN/eval.json)."),
    n: Optional[int] = typer.Option(None, help="Samples per state (default: half the dense rows per state)."),
    sparse: Optional[Path] = typer.Option(None, help="Sparse file of the train references (default: the run's)."),
    f_current: str = typer.Option("read", help="Where F takes the current state from: read (its read-out of the "
                                  "image), fitted (a rope fitted to its image on the task's own drawing; the "
                                  "reproduction's rope rows) or given (the true state vector)."),
    check: bool = typer.Option(False, "--check", help="Add the row METHOD+check: G's draws kept by an outcome "
                               "check learned from the training rows (image tasks; fitted here, 1-8 minutes)."),
) -> None:
    """Score a run and the reference rows against the dense ground truth (specs/evaluation.md)."""
    from contextlib import ExitStack

    from ndiv_cli.common import progress_bar
    from ndiv_train.evaluation.evaluate import evaluate_run, summary_lines
    from ndiv_train.train.runs import read_run_json

    out = out or run_dir / "eval.json"
    with ExitStack() as stack:
        def factory(total):  # the bar starts once the inputs are checked, so errors stay one line
            bar = stack.enter_context(progress_bar())
            task = bar.add_task("evaluate", total=total)
            return lambda k: bar.advance(task, k)

        drawn = f_current == "fitted" or check  # both draw on the task's drawing
        drawing = _drawing(Path(read_run_json(run_dir)["data"]) if drawn else None, drawn)
        result = evaluate_run(run_dir, dense, out, sparse=sparse, n=n, progress_factory=factory, f_current=f_current,
                              drawing=drawing, check=check)
    print("\n".join(summary_lines(result)))
    console.print(f"wrote {out} ({result['runtime_s']} s)")


@app.command("report")
def report_command(
    evals: List[Path] = typer.Argument(..., help="eval.json files or run folders holding one."),
    out: Path = typer.Option(Path("report"), help="Folder for table1.{md,csv,json} and the figures."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Also draw Fig. 2 and Fig. 3 (PNG)."),
    planning: List[Path] = typer.Option([], "--planning", help="A planning-TASK.json of scripts/evaluate_planning.py "
                                                               "(repeatable): its tables follow Table 1."),
) -> None:
    """Table 1 (mean ± std over seeds) and Figures 2-3 from evaluations."""
    from ndiv_train.evaluation.report import write_report

    for path in write_report(evals, out, figures=figures, planning=planning):
        console.print(f"wrote {path}")


def _drawing(data: Optional[Path], needed: bool):
    """The task's own drawing of a run's training file `data` (TrainedRun.drawing: a "fitted" current state
    is refined on it, the outcome check draws on it), None where not `needed`."""
    if not needed:
        return None
    from ndiv_data import outcomes

    return outcomes.drawing(data)


def _proposals(run_dir, data, state, state_vector, image, goal, goal_data, goal_row, goal_field, goal_point,
               tol_cm, tol_deg, m, k, seed, separation, floor, search, f_current, f_run, device):
    from ndiv_cli import plan
    from ndiv_train.plan import propose
    from ndiv_train.sample import load_run
    from ndiv_train.sample.forward_mean import MeanForward

    run = load_run(run_dir, device=device)
    forwards = [load_run(path, device=device) for path in f_run or []]
    for forward in forwards or [run]:
        forward.f_current, forward.drawing = f_current, _drawing(forward.data_path, f_current == "fitted")
    run.forward_from(MeanForward(forwards) if len(forwards) > 1 else (forwards[0] if forwards else None))
    inp = plan.state_input(run, data, state, state_vector, image)
    if f_current == "given" and inp.state is None:
        raise NdivError("--f-current given adds F's motion to the state: give --state or --state-vector, "
                        "not an image alone")
    target = plan.goal_of(run, goal, goal_data, goal_row, goal_field, goal_point, tol_cm, tol_deg)
    props = propose(run, plan.state_vector(run, inp), inp.image, target, m=m, k=k, rng=seed, separation=separation,
                    floor=floor, search=search)
    return run, inp, target, props


RUN_OPT = typer.Option(..., "--run", help="A run folder written by `ndiv-train fit`.")
DATA_OPT = typer.Option(None, help="File whose states table --state reads (default: the run's training file).")
STATE_OPT = typer.Option(None, "--state", help="The state: a row of --data's states table.")
VECTOR_OPT = typer.Option(None, "--state-vector", help="The state as numbers (comma-separated or a .npy).")
IMAGE_OPT = typer.Option(None, "--image", help="The state as a PNG image alone (no --verify).")
GOAL_OPT = typer.Option(None, "--goal", help="The goal next state as numbers (or only the part that counts).")
GOAL_DATA_OPT = typer.Option(None, "--goal-data", help="File whose next_state --goal-row reads (default: the run's).")
GOAL_ROW_OPT = typer.Option(None, "--goal-row", help="The goal: the next state of this row of --goal-data.")
FIELD_OPT = typer.Option([], "--goal-field", help="A state field that counts (repeatable; default: all).")
POINT_OPT = typer.Option(None, "--goal-point", help="One point of the point fields that counts (rope: 0-39).")
TOL_CM_OPT = typer.Option(None, "--tol-cm", help="Position tolerance, cm (default: specs/evaluation.md, 8).")
TOL_DEG_OPT = typer.Option(None, "--tol-deg", help="Angle tolerance, degrees (default: specs/evaluation.md, 8).")
M_OPT = typer.Option(1000, "-m", "--candidates", help="Actions G samples (the budget M).")
SEPARATION_OPT = typer.Option(SEPARATION, help="Least distance between two proposals (normalised action box).")
FLOOR_OPT = typer.Option(FLOOR, help="Alternatives: as plausible as this quantile of those predicted at the goal.")
SEED_OPT = typer.Option(0, help="Seed of the latents.")
SEARCH_OPT = typer.Option("latent", help="latent: search G's latent space for the M candidates; sample: draw them.")
OUT_OPT = typer.Option(None, help="JSON file to write (default: standard output).")
F_CURRENT_OPT = typer.Option("read", help="F's current state: read (from the image), given (the state vector) "
                              "or fitted (a rope fitted to its image, on the task's own drawing).")
F_RUN_OPT = typer.Option(None, "--f-run", help="A run of the same file whose F predicts (default: --run's own); "
                         "given more than once, the mean of their F predicts (an ensemble).")
DEVICE_OPT = typer.Option("cpu", help="cpu or cuda (torch, and Warp for --verify).")


@app.command("propose")
def propose_command(
    run_dir: Path = RUN_OPT, data: Optional[Path] = DATA_OPT, state: Optional[int] = STATE_OPT,
    state_vector: Optional[str] = VECTOR_OPT, image: Optional[Path] = IMAGE_OPT, goal: Optional[str] = GOAL_OPT,
    goal_data: Optional[Path] = GOAL_DATA_OPT, goal_row: Optional[int] = GOAL_ROW_OPT,
    goal_field: List[str] = FIELD_OPT, goal_point: Optional[int] = POINT_OPT,
    tol_cm: Optional[float] = TOL_CM_OPT, tol_deg: Optional[float] = TOL_DEG_OPT,
    m: int = M_OPT, k: int = typer.Option(5, "-k", "--top", help="Proposals to return."),
    separation: float = SEPARATION_OPT, floor: float = FLOOR_OPT, seed: int = SEED_OPT, search: str = SEARCH_OPT,
    f_current: str = F_CURRENT_OPT, f_run: Optional[List[Path]] = F_RUN_OPT,
    verify: bool = typer.Option(False, "--verify", help="Run the proposals through the task's simulator."),
    out: Optional[Path] = OUT_OPT,
    png: Optional[Path] = typer.Option(None, help="PNG of the state with the proposals and their outcomes."),
    device: str = DEVICE_OPT,
) -> None:
    """Which actions, here, would get me there: the k best of M candidate actions G decodes (found by a
    search in its latent space), by F's predicted distance to the goal, k different ways
    (docs/planning.md). --verify simulates them and says which were valid and reached the goal."""
    from ndiv_cli import plan
    from ndiv_data import outcomes
    from ndiv_train.plan.answer import proposal_answer

    run, inp, target, props = _proposals(run_dir, data, state, state_vector, image, goal, goal_data, goal_row,
                                         goal_field, goal_point, tol_cm, tol_deg, m, k, seed, separation, floor, search,
                                         f_current, f_run, device)
    checked = outcomes.verify(inp, props.actions, device) if verify else None
    answer = proposal_answer(run, target, props, inp.source, checked)
    picture = lambda: plan.picture(run, inp, target, props.actions, props.predicted, checked)  # noqa: E731
    for line in plan.write_outputs(answer, out, png, picture):
        console.print(line)
    if checked is not None:
        v = answer["verified"]
        console.print(f"verified: {v['valid']} of {v['of']} valid, {v['at_goal']} at the goal")


@app.command("interpolate")
def interpolate_command(
    run_dir: Path = RUN_OPT, data: Optional[Path] = DATA_OPT, state: Optional[int] = STATE_OPT,
    state_vector: Optional[str] = VECTOR_OPT, image: Optional[Path] = IMAGE_OPT, goal: Optional[str] = GOAL_OPT,
    goal_data: Optional[Path] = GOAL_DATA_OPT, goal_row: Optional[int] = GOAL_ROW_OPT,
    goal_field: List[str] = FIELD_OPT, goal_point: Optional[int] = POINT_OPT,
    tol_cm: Optional[float] = TOL_CM_OPT, tol_deg: Optional[float] = TOL_DEG_OPT,
    m: int = M_OPT, k: int = typer.Option(5, "-k", "--top", help="Proposals to draw the two ends from."),
    separation: float = SEPARATION_OPT, floor: float = FLOOR_OPT, seed: int = SEED_OPT, search: str = SEARCH_OPT,
    f_current: str = F_CURRENT_OPT, f_run: Optional[List[Path]] = F_RUN_OPT,
    from_: int = typer.Option(1, "--from", help="The path's start: proposal rank (1 = best)."),
    to: int = typer.Option(2, "--to", help="The path's end: proposal rank."),
    steps: int = typer.Option(9, help="Points on the path, both ends included."),
    verify: bool = typer.Option(False, "--verify", help="Run the path's actions through the simulator."),
    out: Optional[Path] = OUT_OPT,
    png: Optional[Path] = typer.Option(None, help="PNG of the state with the path's actions and outcomes."),
    device: str = DEVICE_OPT,
) -> None:
    """Safe interpolation: the actions G decodes along the latent path between two proposals of
    `propose` (same options), with D's predicted validity and, with --verify, the true one."""
    from ndiv_cli import plan
    from ndiv_data import outcomes
    from ndiv_train.plan import interpolate
    from ndiv_train.plan.answer import interpolation_answer

    run, inp, target, props = _proposals(run_dir, data, state, state_vector, image, goal, goal_data, goal_row,
                                         goal_field, goal_point, tol_cm, tol_deg, m, k, seed, separation, floor, search,
                                         f_current, f_run, device)
    path = interpolate(run, plan.state_vector(run, inp), inp.image, props, from_ - 1, to - 1, steps)
    checked = outcomes.verify(inp, path["actions"], device) if verify else None
    answer = interpolation_answer(run, path, checked)
    picture = lambda: plan.picture(run, inp, target, path["actions"], path["predicted"], checked)  # noqa: E731
    for line in plan.write_outputs(answer, out, png, picture):
        console.print(line)
    if checked is not None:
        console.print(f"verified: {answer['verified']['valid']} of {steps} points valid")


def main() -> None:
    sys.exit(run(app, "ndiv-train"))


if __name__ == "__main__":
    main()
