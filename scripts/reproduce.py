"""Reproduce Table 1 and Figures 2-3: generate, fit every task x method x seed, evaluate, re-simulate, report.

    python scripts/reproduce.py            # full: ball, rope, roller x vae, gan, ndiv x seeds 0-2 (ball: + ndiv+codes)
    python scripts/reproduce.py --quick    # a few minutes: ball only, 5,700-step fits from the presets, 1 seed

Multi-state tasks (rope, roller) get 10 held-out states (`--test-states 10`, `--dense-n 8000`: n = 4,000 samples per
state and row), 20,000 image-only states for the encoders (`--image-states 20000`) and dense_seen.h5 (`--seen-states
4`, the first four training states), on which every run is evaluated too (RUN/eval_seen.json, re-simulated: the
seen-states protocol, specs/evaluation.md section 7). `--states M` spreads the 600 pushes over M training states
instead of the task's 32; below 2 pushes a state there is no dense_seen.h5 (no seen-states references).

Every step is the public command a user would type (ndiv-data generate, ndiv-train fit / evaluate /
report, scripts/resimulate.py, scripts/evaluate_planning.py: the proposals of each task's runs for goals,
section 8 of specs/evaluation.md), run as a child process and logged with its wall time to
OUT/reproduce.json. Finished steps are skipped when re-run, so an interrupted reproduction resumes.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ndiv_train.evaluation.references import MIN_STATE_ACTIONS
from ndiv_train.train.presets import preset_path

HERE = Path(__file__).resolve().parent
# Extra rows beyond the seed: a name usable in --methods -> (the trainer's method, its config overrides).
VARIANTS = {"ndiv+codes": ("ndiv", ["--set", "latent_codes=8"])}  # a latent with a discrete part (docs/training.md)
# The full run trains each row with its preset, ndiv_train/presets/TASK/ROW.toml, where one exists (the
# measured settings, each file saying why), as `ndiv-train fit` does by default; the quick run names
# --preset none: the trainer's defaults with short fits.
FULL = {"tasks": "ball,rope,roller", "methods": "vae,gan,ndiv", "seeds": "0,1,2", "dense_n": 20_000, "n_eval": None,
        "steps": None, "ae_steps": None, "resim_actions": 1000, "presets": True, "quick_configs": False,
        "extra_rows": {"ball": "ndiv+codes"}, "planning": True}
# The full run's extra rows, per task, when --methods is not given: ndiv+codes on ball only. Its rope and roller
# presets are not tuned (no conditioning noise; on data without image-only states it was below ndiv on every
# claim metric, docs/results.md), and their 6 fits would take the run past 3 hours; `--methods` adds them.
# The quick run (make demo): ball, one seed, every row from its preset at 5,700 steps (6,000 with the autoencoder's),
# and where scripts/quick/TASK-ROW.toml exists that file over the preset (what a short fit needs, with its figures).
# ndiv first: the longest fit starts at once, the two baselines share the other core.
QUICK = {"tasks": "ball", "methods": "ndiv,vae,gan", "seeds": "0", "dense_n": 10_000, "n_eval": None,
         "steps": 5700, "ae_steps": None, "resim_actions": 500, "presets": True, "quick_configs": True,
         "planning": False}  # its planning evaluation (220 s for the three ball runs) would take make demo past 6 min
# Where F takes the current state from in the evaluations, per task (default: its read-out of the image).
# Rope's F adds its motion to the rope fitted to the image on the task's own drawing (`--f-current fitted`): 0.09 cm
# per particle against its encoder's 2.2, F 19.0% of no-move's error for ndiv's samples (Table 1), ~11 s a state.
F_CURRENT = {"rope": "fitted"}
# ndiv's evaluations on these tasks add the row ndiv+check (`--check`: G's draws kept by the outcome check
# learned from the training rows, sample/outcome_check.py). Roller, 3 fits of the preset: SW 0.0579 -> 0.052
# (`train` 0.0529), outcome validity 0.742 -> 0.78; ~1.5 minutes a run (docs/results.md).
CHECK_TASKS = ("roller",)
# Planning on F's chain net on the push alone (--f-plain), a quarter of the passes: rope 807 s, not 2,737 (results.md)
PLANNING_F_PLAIN = ("rope",)
SEEN_STATES = 4  # training states in dense_seen.h5, for multi-state tasks
PUSHES = 600  # sparse samples of every task, as in the seed
# Multi-state tasks, the full run: 10 held-out states as the seed's authors used (4 made a noisy figure), at 8,000
# dense rows each (40,000 samples per row, as 4 x 10,000), and 20,000 states rendered without pushes, from which the
# encoders learn to read a state (docs/results.md, "Image-only states": roller F heading 26% -> 22% of no-move's).
MULTI = {"test_states": 10, "dense_n": 8_000, "image_states": 20_000}


def tool(name: str) -> str:
    """A console script of this environment (beside the running Python), else from PATH."""
    beside = Path(sys.executable).parent / name
    found = str(beside) if beside.exists() else shutil.which(name)
    if not found:
        sys.exit(f"reproduce: error: {name} is not installed (run `make install` first)")
    return found


class Stopped(Exception):
    """A step not run, or cut short, because another step failed first."""


class Log:
    """Runs commands, records each one's command line, wall time and exit code in reproduce.json.

    Steps run in threads (`--jobs`). The first one that fails prints its error at once, stops the steps running
    beside it (a fit resumes from its last checkpoint on the next run) and keeps new ones from starting."""

    def __init__(self, out: Path, settings: dict):
        self.path = out / "reproduce.json"
        self.record = {"started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "settings": settings,
                       "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                                   "python": platform.python_version()}, "steps": []}
        self.lock = threading.Lock()  # fits run in threads and log concurrently
        self.children: set[subprocess.Popen] = set()
        self.failed: str | None = None  # the first failure's error line

    def run(self, label: str, argv: list[str], env=None) -> None:
        start = time.perf_counter()
        with self.lock:
            if self.failed:
                raise Stopped(label)
            print(f"[{time.strftime('%H:%M:%S')}] {label}: {' '.join(argv)}", flush=True)
            child = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            self.children.add(child)
        out, err = child.communicate()
        seconds = round(time.perf_counter() - start, 1)
        with self.lock:
            self.children.discard(child)
            if self.failed:  # stopped by another step's failure: not this step's error
                raise Stopped(label)
            self.record["steps"].append({"label": label, "argv": argv, "seconds": seconds, "rc": child.returncode})
            self.save()
            if child.returncode != 0:
                tail = (err or out).strip().splitlines()[-5:]
                print("\n".join(f"    {line}" for line in tail), file=sys.stderr, flush=True)
                self.failed = f"reproduce: error: {label} failed (exit {child.returncode})"
                for other in self.children:
                    other.terminate()
                raise Stopped(label)
        print(f"[{time.strftime('%H:%M:%S')}] {label}: done in {seconds} s", flush=True)

    def save(self) -> None:
        self.path.write_text(json.dumps(self.record, indent=1))


def check_tasks(tasks: list[str]) -> None:
    from ndiv_data.tasks import task_names

    missing = [t for t in tasks if t not in task_names()]
    if missing:
        sys.exit(f"reproduce: error: task(s) {', '.join(missing)} not registered (known: {', '.join(task_names())}); "
                 f"pass --tasks to choose")


def multi_state(task: str) -> bool:
    from ndiv_data.tasks import get_task

    return not get_task(task).fixed_state


def generate(log: Log, out: Path, task: str, cfg: dict) -> Path:
    folder = out / "data" / task
    multi = multi_state(task)
    dense_n = cfg["dense_n"] if not multi or cfg.get("dense_n_set") else MULTI["dense_n"]
    # The seen-states references are each state's own training actions: with --states near 600 a state has
    # fewer than the evaluation needs (MIN_STATE_ACTIONS), so such data has no dense_seen.h5.
    seen = multi and (not cfg.get("states") or PUSHES // cfg["states"] >= MIN_STATE_ACTIONS)
    extra = ["--test-states", str(MULTI["test_states"]), "--image-states", str(MULTI["image_states"])] if multi else []
    extra += ["--states", str(cfg["states"])] if multi and cfg.get("states") else []  # else the task's (32)
    extra += ["--seen-states", str(SEEN_STATES)] if seen else []
    wanted = ["dense.h5"] + (["dense_seen.h5"] if seen else [])
    if not all((folder / name).exists() for name in wanted):
        log.run(f"generate {task}", [tool("ndiv-data"), "generate", task, "--n", str(PUSHES), "--dense-n",
                                     str(dense_n), *extra, "--out", str(folder)])
    return folder


def threads_env(threads: int) -> dict:
    """Parallel jobs share the cores: each child's BLAS/OpenMP pools get cores // jobs threads."""
    return dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads),
                OPENBLAS_NUM_THREADS=str(threads))


def fit_request(task: str, row: str, cfg: dict) -> tuple[str | None, Path | None, dict, list[str]]:
    """What a row's fit asks the trainer for: (--preset, --config file, the options, the --set pairs).
    `fit` puts it on the command line and `row_config` composes it as the trainer does."""
    method, sets = VARIANTS.get(row, (row, []))
    preset = (f"{task}/{row}" if preset_path(task, row) else None) if cfg["presets"] else "none"
    quick = HERE / "quick" / f"{task}-{row}.toml"
    options = {"method": method} | {k: cfg[k] for k in ("steps", "ae_steps") if cfg[k]}  # over the preset's
    return preset, (quick if cfg["quick_configs"] and quick.exists() else None), options, sets


def fit(log: Log, data: Path, task: str, run: Path, row: str, seed: int, cfg: dict, threads: int,
        f_from: Path | None = None) -> None:
    preset, config, options, sets = fit_request(task, row, cfg)
    resume = (run / "config.json").exists()  # finishes an interrupted run; a finished one returns at once
    argv = [tool("ndiv-train"), "fit", "--data", str(data / "sparse.h5"), "--seed", str(seed), "--out", str(run),
            "--quiet", *(["--preset", preset] if preset and not resume else []), *sets]
    argv += ["--config", str(config)] if config else []
    argv += [a for k, v in options.items() for a in (f"--{k.replace('_', '-')}", str(v))]
    if resume:  # keeping the preset it started from (and the F it took)
        argv.append("--resume")
    elif f_from is not None:
        argv += ["--f-from", str(f_from)]
    log.run(f"fit {run.name}", argv, threads_env(threads))


def row_config(task: str, row: str, cfg: dict):
    """The TrainConfig a row's fit starts from here (its seed aside): `fit_request` composed by the trainer's
    own `new_config`, the config file under the options under --set, as `ndiv-train fit` merges them."""
    from ndiv_train.train.config import load_config_file, parse_assignments
    from ndiv_train.train.runs import new_config

    preset, config, options, sets = fit_request(task, row, cfg)
    values = (load_config_file(config) if config else {}) | options | parse_assignments(sets[1::2])
    return new_config(task, values, row, preset)


def f_donors(runs: list[tuple], cfg: dict) -> dict:
    """{run folder: the ndiv run of its task and seed whose F its fit takes (`--f-from`)}: every other row
    whose F (train/f_from.py, F_FIELDS) is the ndiv row's, where that F has its own encoder. F does not
    depend on the generative model, so it is trained once per task and seed (on rope more than half of a
    fit's time; docs/results.md, "The run")."""
    from ndiv_train.train.f_from import F_FIELDS

    donors = {}
    for task, run, row, seed in runs:
        donor = next((q[1] for q in runs if q[0] == task and q[2] == "ndiv" and q[3] == seed), None)
        if donor is None or row == "ndiv":
            continue
        mine, theirs = row_config(task, row, cfg), row_config(task, "ndiv", cfg)
        if theirs.f_encoder == "state" and all(getattr(mine, k) == getattr(theirs, k) for k in F_FIELDS):
            donors[run] = donor
    return donors


def current_of(task: str) -> str:
    """`--f-current` of the task's evaluations (F_CURRENT, else read)."""
    return F_CURRENT.get(task, "read")


def evaluate_argv(run: Path, dense: Path, out: Path, cfg: dict, task: str, check: bool = False) -> list[str]:
    argv = [tool("ndiv-train"), "evaluate", "--run", str(run), "--dense", str(dense), "--out", str(out),
            "--f-current", current_of(task)]
    return argv + (["--n", str(cfg["n_eval"])] if cfg["n_eval"] else []) + (["--check"] if check else [])


def evaluate(log: Log, data: Path, task: str, run: Path, cfg: dict, threads: int, method: str = "") -> None:
    """The held-out evaluation (eval.json), then the seen-states one if the data has it (eval_seen.json),
    each re-simulated."""
    newest = max((p.stat().st_mtime for p in (run / "checkpoints").glob("*.pt")), default=float("inf"))
    current = current_of(task)
    check = method == "ndiv" and task in CHECK_TASKS

    def finished(path: Path) -> bool:  # written after the last checkpoint, F from `current`, re-simulated, all rows
        if not path.exists() or path.stat().st_mtime <= newest:
            return False
        saved = json.loads(path.read_text())
        has_check = any(row.endswith("+check") for row in saved.get("rows", {}))
        return saved.get("f_current", "read") == current and "resimulated" in saved and has_check == check

    done, seen = run / "eval.json", run / "eval_seen.json"
    for path, dense, what in ((done, data / "dense.h5", ""), (seen, data / "dense_seen.h5", " on seen states")):
        if (path is seen and not dense.exists()) or finished(path):
            continue
        log.run(f"evaluate {run.name}{what}", evaluate_argv(run, dense, path, cfg, task, check),
                threads_env(threads))
        log.run(f"resimulate {run.name}{what}", [sys.executable, str(HERE / "resimulate.py"), str(path),
                                                  "--max-actions", str(cfg["resim_actions"])], threads_env(threads))


def planning(log: Log, out: Path, data: Path, task_runs: list[tuple], threads: int, goals: int | None) -> list[Path]:
    """One task's planning evaluation (specs/evaluation.md, section 8) when an ndiv run ranks its references; skipped
    when newer than every eval.json and ranked as F_CURRENT, PLANNING_F_PLAIN and `goals` (None: the default) ask."""
    if not any(r[2] == "ndiv" for r in task_runs):
        return []
    task, plain = task_runs[0][0], task_runs[0][0] in PLANNING_F_PLAIN
    path = out / "planning" / f"planning-{task}.json"
    evals = [r[1] / "eval.json" for r in task_runs]
    saved = json.loads(path.read_text()) if path.exists() else {}
    if not (saved and all(e.exists() and e.stat().st_mtime < path.stat().st_mtime for e in evals)
            and (saved.get("f_current", "read"), saved.get("f_plain", False)) == (current_of(task), plain)
            and goals in (None, saved.get("goals_per_state"))):
        path.parent.mkdir(parents=True, exist_ok=True)
        argv = ["--dense", str(data / "dense.h5"), "--runs", *[str(r[1]) for r in task_runs], "--f-current",
                current_of(task), *(["--f-plain"] if plain else []), *(["--goals", str(goals)] if goals else []),
                "--out", str(path)]
        log.run(f"planning {task}", [sys.executable, str(HERE / "evaluate_planning.py"), *argv], threads_env(threads))
    return [path]


def planned_runs(out: Path, tasks: list[str], methods: list[str], seeds: list[int], extra: dict) -> list[tuple]:
    """(task, run folder, row, seed) of every fit: each task's ndiv runs first (the other rows of a seed may
    take their F from its ndiv run: f_donors), then its other methods and extra rows seed by seed, so
    that the rows of the seeds whose ndiv run ends first fill the cores beside the last ndiv fit."""
    rows = {task: methods + (extra[task].split(",") if task in extra else []) for task in tasks}
    runs = []
    for task in tasks:
        first = [(task, s, "ndiv") for s in seeds if "ndiv" in rows[task]]
        rest = [(task, s, m) for s in seeds for m in rows[task] if m != "ndiv"]
        runs += [(t, out / "runs" / f"{t}-{m}-s{s}", m, s) for t, s, m in first + rest]
    return runs


def run_all(args, cfg: dict, log: Log, out: Path, tasks: list[str], methods: list[str], seeds: list[int]) -> None:
    """Generate, fit and evaluate every run (`--jobs` at a time), each task's planning, then the report."""
    folders = {task: generate(log, out, task, cfg) for task in tasks}
    runs = planned_runs(out, tasks, methods, seeds, {} if args.methods else cfg.get("extra_rows", {}))
    threads = max(1, (os.cpu_count() or 1) // args.jobs)
    left = {task: sum(r[0] == task for r in runs) for task in tasks}
    plans: dict = {}
    lock = threading.Lock()
    donors = f_donors(runs, cfg)
    fitted = {r[1]: threading.Event() for r in runs}  # set when a run's fit has ended (or failed)

    def fit_and_evaluate(r) -> None:  # a run is evaluated as soon as it is trained, beside the longer fits
        donor = donors.get(r[1])
        if donor is not None:  # its ndiv run comes earlier in `runs`, so it is running or done: no deadlock
            fitted[donor].wait()
        try:
            fit(log, folders[r[0]], r[0], r[1], r[2], r[3], cfg, threads, donor)
        finally:
            fitted[r[1]].set()
        evaluate(log, folders[r[0]], r[0], r[1], cfg, threads, r[2])
        with lock:
            left[r[0]] -= 1
            last = left[r[0]] == 0
        if last and cfg["planning"]:  # the task's last run: its planning evaluation, beside the next task's fits
            plans[r[0]] = planning(log, out, folders[r[0]], [q for q in runs if q[0] == r[0]], threads,
                                   cfg.get("planning_goals"))

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        list(pool.map(fit_and_evaluate, runs))
    seen = [str(r[1] / "eval_seen.json") for r in runs if (r[1] / "eval_seen.json").exists()]
    planning_files = [p for task in tasks for p in plans.get(task, [])]
    log.run("report", [tool("ndiv-train"), "report", *[str(r[1]) for r in runs], *seen, "--out", str(out / "report"),
                       *[a for p in planning_files for a in ("--planning", str(p))]])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the few-minute variant (ball, 5,700-step fits, 1 seed)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: runs/reproduce or runs/reproduce-quick)")
    parser.add_argument("--tasks", help="comma-separated tasks")
    parser.add_argument("--methods", help=f"comma-separated methods, or the extra rows {', '.join(VARIANTS)}")
    parser.add_argument("--seeds", help="comma-separated seeds")
    parser.add_argument("--steps", type=int, help="stage-2 steps per fit (default: the trainer's, or quick's)")
    parser.add_argument("--ae-steps", type=int, help="stage-1 (autoencoder) steps per fit")
    parser.add_argument("--dense-n", type=int, help="dense rows per held-out state (half truth, half oracle); "
                                                    "default 20,000 on ball, 8,000 on rope and roller")
    parser.add_argument("--n-eval", type=int, help="samples per state and row (at most dense-n / 2)")
    parser.add_argument("--states", type=int, help="training states of rope and roller, the same 600 pushes "
                                                   "spread over them (default: the task's, 32)")
    parser.add_argument("--planning", action=argparse.BooleanOptionalAction, default=None,
                        help="the planning evaluation of every task (default: on, off with --quick)")
    parser.add_argument("--planning-goals", type=int, help="goals per test state there (default: 20; ball 200)")
    parser.add_argument("--jobs", type=int, default=max(1, min(2, os.cpu_count() or 1)), help="fits in parallel")
    args = parser.parse_args(argv)
    for name in ("states", "planning_goals"):  # counts: one error line before anything runs
        if getattr(args, name) is not None and getattr(args, name) < 1:
            sys.exit(f"reproduce: error: --{name.replace('_', '-')} takes a positive count, got {getattr(args, name)}")
    cfg = dict(QUICK if args.quick else FULL, dense_n_set=args.dense_n is not None)
    for key in ("tasks", "methods", "seeds", "steps", "ae_steps", "dense_n", "n_eval", "states", "planning",
                "planning_goals"):
        if getattr(args, key) is not None:
            cfg[key] = getattr(args, key)
    out = args.out or Path("runs") / ("reproduce-quick" if args.quick else "reproduce")  # runs/ is git-ignored
    out.mkdir(parents=True, exist_ok=True)
    tasks, methods = cfg["tasks"].split(","), cfg["methods"].split(",")
    seeds = [int(s) for s in str(cfg["seeds"]).split(",")]
    check_tasks(tasks)
    log = Log(out, {**cfg, "quick": args.quick, "jobs": args.jobs})
    start = time.perf_counter()
    try:
        run_all(args, cfg, log, out, tasks, methods, seeds)
    except Stopped:
        sys.exit(f"{log.failed}; the steps beside it were stopped: the same command resumes (finished steps are "
                 f"skipped, a fit goes on from its last checkpoint)")
    log.record["total_seconds"] = round(time.perf_counter() - start, 1)
    log.save()
    print(f"reproduction finished in {log.record['total_seconds']} s: {out / 'report' / 'table1.md'}")
    if args.quick:
        table = json.loads((out / "report" / "table1.json").read_text())["table"]
        print("\n".join(verdict(table, tasks[0], cfg)))
    return 0


def verdict(table: dict, task: str, cfg: dict) -> list[str]:
    """Three lines on the quick run's table: ndiv's modes and validity against the baselines', the comparisons
    on JSD, SW and coverage with the `train` and `smoothed` replays beside them, and where the full results are."""
    rows = table[task]
    names = {"ndiv": "ndiv", "vae": "cVAE", "gan": "cGAN"}
    present = [m for m in names if m in rows]

    def mean(row: str, key: str) -> float:
        return rows[row][key]["mean"]

    def modes(row: str) -> str:
        return f"{mean(row, 'modes_hit'):.0f} of {mean(row, 'num_modes'):.0f} modes, validity {mean(row, 'validity'):.3f}"

    lines = ["verdict: " + "; ".join(f"{names[m]} {modes(m)}" for m in present)]
    better = {"jsd": lambda a, b: a < b, "sw": lambda a, b: a < b, "coverage": lambda a, b: a > b}
    ahead = [k for k, wins in better.items() if all(wins(mean("ndiv", k), mean(m, k)) for m in present if m != "ndiv")]
    refs = {r: f"{r} replay" for r in ("train", "smoothed") if r in rows}
    shown = present + list(refs)
    cells = ", ".join(f"{k} " + " / ".join(f"{mean(m, k):.3f}" for m in shown) for k in better)
    beaten = "".join(f"; of the {name} on " + (", ".join(k for k in better if better[k](mean("ndiv", k), mean(r, k)))
                                               or "none of them") for r, name in refs.items())
    lines.append(f"         {cells} ({' / '.join({**names, **refs}[m] for m in shown)}): ndiv is ahead of "
                 f"both baselines on {', '.join(ahead) or 'none of them'}{beaten}")
    steps = f"{cfg['steps']}-step fits" if cfg["steps"] else "the presets' fits"
    lines.append(f"         {steps} of seed(s) {cfg['seeds']}, one task; the full results (3 seeds, ball, rope and "
                 "roller, against the strongest reference rows): docs/results.md")
    return lines


if __name__ == "__main__":
    sys.exit(main())
