"""Held-out quality against the number of training states, the same 600 pushes spread over M states.

    python benchmarks/curve_training_states.py --task roller --states 32,128,600 --methods ndiv,vae --seeds 0

Each M is one `scripts/reproduce.py --tasks TASK --states M --no-planning --out OUT/mM`: the full run's data
(10 held-out states of 8,000 dense rows, 20,000 image-only states, and the seen-states file where a state
has at least 2 pushes), the presets' fits, the evaluations (with `ndiv+check` where the script adds it), the
re-simulation and the report. Finished steps are skipped, so a curve can grow by one M or one seed at a time.
Each M has its own held-out states (the ids after its training states), so the `train` row is printed per M.
The table: held-out mean over the seeds of JSD, SW, validity, coverage, outcome validity and F's error beside
no-move's on the row's own re-simulated actions (specs/evaluation.md, sections 3-5); the last line, the same
figures as one JSON object.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = (("jsd", "JSD ↓"), ("sw", "SW ↓"), ("validity", "validity ↑"), ("coverage", "coverage ↑"),
           ("outcome_validity", "outcome validity ↑"), ("fwd_pos_cm", "F (cm) ↓"), ("nomove_pos_cm", "no-move (cm)"),
           ("fwd_angle_deg", "F (deg) ↓"), ("nomove_angle_deg", "no-move (deg)"))
REFERENCES = ("train",)  # the pooled training actions replayed: the row a learned model must beat


def run_curve(task: str, states: list[int], methods: str, seeds: str, out: Path, jobs: int) -> None:
    for m in states:
        argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--tasks", task, "--methods", methods,
                "--seeds", seeds, "--states", str(m), "--no-planning", "--jobs", str(jobs), "--out", str(out / f"m{m}")]
        print(f"curve: M = {m}: {' '.join(argv)}", flush=True)
        if subprocess.run(argv).returncode != 0:
            sys.exit(f"curve_training_states: error: the run for M = {m} failed (its log: {out / f'm{m}'})")


def collect(task: str, states: list[int], methods: list[str], out: Path) -> dict:
    """{M: {row: {"seeds": how many, metric: mean over them}}}: the learned rows (and their `+check` rows),
    then `train`."""
    curve = {}
    for m in states:
        path = out / f"m{m}" / "report" / "table1.json"
        rows = json.loads(path.read_text())["table"].get(task) if path.exists() else None
        if rows is None:
            sys.exit(f"curve_training_states: error: {path} holds no {task} table (run the curve for M = {m} first)")
        shown = [r for r in rows if r.split("+")[0] in methods and r.split("+")[-1] in ("check", r)]
        curve[m] = {row: {"seeds": rows[row]["jsd"].get("count", 1),
                          **{k: rows[row][k]["mean"] for k, _ in COLUMNS if k in rows[row]}}
                    for row in shown + [r for r in REFERENCES if r in rows]}
    return curve


def table(curve: dict) -> list[str]:
    """Markdown rows, one per M and row; a metric the row lacks is a dash."""
    lines = ["| M | row | seeds | " + " | ".join(title for _, title in COLUMNS) + " |",
             "|---|---|---|" + "---|" * len(COLUMNS)]
    for m, rows in curve.items():
        for row, values in rows.items():
            cells = [f"{values[k]:.4g}" if k in values else "–" for k, _ in COLUMNS]
            lines.append(f"| {m} | {row} | {values['seeds']} | " + " | ".join(cells) + " |")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="roller", help="a multi-state task (rope or roller)")
    parser.add_argument("--states", default="32,128,600", help="comma-separated training-state counts M")
    parser.add_argument("--methods", default="ndiv,vae", help="comma-separated rows to fit (their presets)")
    parser.add_argument("--seeds", default="0", help="comma-separated seeds")
    parser.add_argument("--jobs", type=int, default=2, help="fits in parallel")
    parser.add_argument("--out", type=Path, help="output folder (default: runs/curve-TASK)")
    parser.add_argument("--table-only", action="store_true", help="print the table of the finished runs only")
    args = parser.parse_args(argv)
    try:
        states = [int(s) for s in args.states.split(",")]
    except ValueError:
        sys.exit(f"curve_training_states: error: --states takes comma-separated integers, got {args.states!r}")
    args.out = args.out or Path("runs") / f"curve-{args.task}"  # runs/ is git-ignored
    if not args.table_only:
        run_curve(args.task, states, args.methods, args.seeds, args.out, args.jobs)
    curve = collect(args.task, states, args.methods.split(","), args.out)
    print("\n".join(table(curve)))
    print(json.dumps({"task": args.task, "curve": curve}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
