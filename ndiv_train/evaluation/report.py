"""`ndiv-train report`: Table 1 (Markdown, CSV, JSON; mean ± std over seeds) and Figures 2-3.

Reads any number of eval.json files (or run folders holding one), groups them by task and row,
applies the tie rule of specs/evaluation.md (section 4) and checks the issue's claims per task.
Evaluations on seen-states files (`"state_set": "seen"`, section 7) form their own tables, one per
task, after Table 1: they are never averaged with the held-out ones, and the tie rule and the claims
apply per table.
"""
from __future__ import annotations

import csv
import io
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import write_text_atomic
from ndiv_train.evaluation.evaluate import read_eval
from ndiv_train.evaluation.references import REFERENCES
from ndiv_train.evaluation.scoring import METRIC_BY_KEY, METRICS

METHOD_ORDER = ("vae", "gan", "ndiv")
TIE_FRACTION = 0.1
SEED_KEYS = ("fd", "jsd", "next_fd", "next_jsd")  # the seed's Table 1 columns
RESIM_KEYS = ("outcome_validity", "resim_error", "resim_fd", "resim_sw", "resim_jsd")
FORWARD_KEYS = ("fwd_pos_cm", "nomove_pos_cm", "sim_pos_cm", "fwd_angle_deg", "nomove_angle_deg", "sim_angle_deg")
GROUPS = (("As in the seed", SEED_KEYS),
          ("Beyond the seed", tuple(m.key for m in METRICS if m.key not in SEED_KEYS + RESIM_KEYS + FORWARD_KEYS)),
          ("Re-simulation (scripts/resimulate.py)", RESIM_KEYS),
          ("Forward model in physical units (each row's own actions, re-simulated)", FORWARD_KEYS))
CLAIM_KEYS = ("jsd", "sw", "coverage", "validity", "outcome_validity")  # ndiv against the best baseline on each
REPLAY = "train"  # the training actions replayed: the reference a state-blind learner could copy
SMOOTHED = "smoothed"  # the same with Gaussian noise: a kernel density estimate (specs, section 4)
SEEN = "seen"  # the eval JSON's state_set of a seen-states evaluation
SEEN_HEADING = "{task} — seen states (training states)"


def find_evals(paths) -> list[dict]:
    if not paths:
        raise NdivError("report needs at least one eval.json or run folder")
    return [read_eval(p) for p in paths]


def by_state_set(evals: list[dict]) -> tuple[list[dict], list[dict]]:
    """(held-out evaluations, seen-states evaluations); one without a state_set is held-out."""
    return [e for e in evals if e.get("state_set") != SEEN], [e for e in evals if e.get("state_set") == SEEN]


def _row_order(names) -> list[str]:
    methods = [m for m in METHOD_ORDER if m in names]
    extras = sorted(n for n in names if n not in METHOD_ORDER and n not in REFERENCES)
    return methods + extras + [r for r in REFERENCES if r in names]


def aggregate(evals: list[dict]) -> dict:
    """{task: {row: {metric: {mean, std, count}}}}; references counted once per (task, seed)."""
    values = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    seen_refs = set()
    for ev in sorted(evals, key=lambda e: (e["task"], e["seed"], e.get("method", ""))):
        task = ev["task"]
        fresh = (task, ev["seed"]) not in seen_refs
        seen_refs.add((task, ev["seed"]))
        for row, scores in ev["rows"].items():
            if row in REFERENCES and not fresh:
                continue
            for key, value in scores.items():
                if value is not None:
                    values[task][row][key].append(float(value))
    table = {}
    for task, rows in values.items():
        table[task] = {}
        for row in _row_order(rows):
            table[task][row] = {k: _stats(v) for k, v in sorted(rows[row].items())}
    return table


def _stats(v: list[float]) -> dict:
    return {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else None, "count": len(v)}


def _mean(rows: dict, row: str, key: str):
    cell = rows.get(row, {}).get(key)
    return None if cell is None else cell["mean"]


def non_discriminative(rows: dict) -> list[str]:
    """Metrics under which `gaussian` comes within 10 % of the uniform-oracle gap of `oracle`."""
    out = []
    for m in METRICS:
        g, o, u = (_mean(rows, r, m.key) for r in ("gaussian", "oracle", "uniform"))
        if None not in (g, o, u) and abs(g - o) <= TIE_FRACTION * abs(u - o):
            out.append(m.key)
    return out


def _beats(metric, a: float, b: float) -> bool:
    return a > b if metric.higher_is_better else a < b


def claims(rows: dict) -> list[str]:
    """The claims, checked on the means, each against the strongest other row: ndiv against the BEST
    baseline on each metric, against the `smoothed` replay on each, against the `train` replay row (JSD,
    SW; outcome validity within 0.05; coverage at least twice), and the forward model against no-move (at
    most a quarter of its error)."""
    if not all(m in rows for m in METHOD_ORDER):
        return []
    lines = []
    for key in CLAIM_KEYS:
        metric = METRIC_BY_KEY[key]
        nd = _mean(rows, "ndiv", key)
        others = {m: _mean(rows, m, key) for m in ("vae", "gan") if _mean(rows, m, key) is not None}
        if nd is None or not others:
            continue
        best = max(others, key=lambda m: others[m] if metric.higher_is_better else -others[m])
        lines.append(f"ndiv {'beats' if _beats(metric, nd, others[best]) else 'does NOT beat'} the best baseline "
                     f"({best}) on {metric.label} ({nd:.3f} vs {others[best]:.3f})")
    for key in CLAIM_KEYS:  # the smoothed replay: the strongest reference on the metrics that see shape
        metric, nd, ref = METRIC_BY_KEY[key], _mean(rows, "ndiv", key), _mean(rows, SMOOTHED, key)
        if nd is not None and ref is not None:
            lines.append(f"ndiv {'beats' if _beats(metric, nd, ref) else 'does NOT beat'} the smoothed replay on "
                         f"{metric.label} ({nd:.3f} vs {ref:.3f})")
    replay = {k: _mean(rows, REPLAY, k) for k in ("jsd", "sw", "coverage", "outcome_validity")}
    for key in ("jsd", "sw"):
        nd = _mean(rows, "ndiv", key)
        if nd is not None and replay[key] is not None:
            lines.append(f"ndiv {'beats' if nd < replay[key] else 'does NOT beat'} the train replay on "
                         f"{METRIC_BY_KEY[key].label} ({nd:.3f} vs {replay[key]:.3f})")
    nd = _mean(rows, "ndiv", "outcome_validity")
    if nd is not None and replay["outcome_validity"] is not None:
        ok = nd >= replay["outcome_validity"] - 0.05
        lines.append(f"ndiv outcome validity {'is' if ok else 'is NOT'} within 0.05 of the train replay's "
                     f"({nd:.3f} vs {replay['outcome_validity']:.3f})")
    nd = _mean(rows, "ndiv", "coverage")
    if nd is not None and replay["coverage"] is not None:
        lines.append(f"ndiv coverage {'is' if nd >= 2 * replay['coverage'] else 'is NOT'} at least twice the train "
                     f"replay's ({nd:.3f} vs {replay['coverage']:.3f})")
    for unit in ("pos_cm", "angle_deg"):
        f, still = _mean(rows, "ndiv", f"fwd_{unit}"), _mean(rows, "ndiv", f"nomove_{unit}")
        if f is not None and still:
            lines.append(f"ndiv's forward model error {'is' if f <= still / 4 else 'is NOT'} at most a quarter of "
                         f"no-move's on its samples ({METRIC_BY_KEY['fwd_' + unit].label}: {f:.2f} vs {still:.2f})")
    return lines


def _cell(stats: dict | None, seeds: int) -> str:
    """mean ± std; a cell that fewer seeds filled than its row's others says how many."""
    if stats is None:
        return "–"
    text = f"{stats['mean']:.4f}"
    text = text if stats["std"] is None else f"{text} ± {stats['std']:.4f}"
    return text if stats["count"] >= seeds else f"{text} ({stats['count']} of {seeds} seeds)"


def _columns(rows: dict, keys) -> list[str]:
    return [k for k in keys if any(k in r for r in rows.values())]


def markdown(table: dict, evals: list[dict], seen_table: dict | None = None, seen_evals: list[dict] = ()) -> str:
    """Table 1 (held-out states), then the seen-states tables, if any."""
    out = []
    if table or not seen_table:
        out += ["# Table 1", "", "Mean ± std (ddof 1) over seeds; cells with one seed show the mean only. "
                "Protocol: specs/evaluation.md. † = the metric cannot rank methods for this task (tie rule).", ""]
        out += _sections(table, evals, "{task}", "`train`: the training actions themselves")
    if seen_table:
        out += ["# Seen states (training states)", "",
                "The second protocol (specs/evaluation.md, section 7): the test states are training states, "
                "scored against a dense file of those same states (dense_seen.h5). Never averaged with Table 1; "
                "mean ± std over seeds, † and the claims as there, per table.", ""]
        out += _sections(seen_table, list(seen_evals), SEEN_HEADING, "`train`: each state's own training actions")
    return "\n".join(out)


CURRENT_NOTES = {"read": "read off the image by F", "fitted": "the chain fitted to the image on the task's drawing",
                 "given": "the true state given (not a claim row)"}  # eval.json's f_current


def _sections(table: dict, evals: list[dict], heading: str, train_note: str) -> list[str]:
    out = []
    for task, rows in table.items():
        ties = set(non_discriminative(rows))
        seeds = sorted({e["seed"] for e in evals if e["task"] == task})
        sizes = sorted({e["n"] for e in evals if e["task"] == task})
        currents = sorted({e.get("f_current", "read") for e in evals if e["task"] == task})
        out += [f"## {heading.format(task=task)}", "", f"seeds: {', '.join(map(str, seeds))}; "
                f"n = {', '.join(map(str, sizes))} samples per test state and row ({train_note})"
                + ("" if currents == ["read"] else f"; F's current state: "
                   f"{', '.join(CURRENT_NOTES.get(c, c) for c in currents)}"), ""]
        for title, keys in GROUPS:
            cols = _columns(rows, keys)
            if not cols:
                continue
            head = [METRIC_BY_KEY[k].label + (" †" if k in ties else "") + (" ↑" if METRIC_BY_KEY[k].higher_is_better else " ↓")
                    for k in cols]
            out += [f"### {title}", "", "| row | " + " | ".join(head) + " |", "|---" * (len(cols) + 1) + "|"]
            for row, cells in rows.items():
                seeds_here = max(c["count"] for c in cells.values())
                out.append(f"| {row} | " + " | ".join(_cell(cells.get(k), seeds_here) for k in cols) + " |")
            out.append("")
        if ties:
            out += [f"Under {', '.join(METRIC_BY_KEY[k].label for k in sorted(ties))} the fitted Gaussian ties the "
                    f"oracle on {task}: these metrics cannot rank methods for this task.", ""]
        for line in claims(rows):
            out.append(f"- {line}")
        out.append("")
    return out


def write_csv(path: Path, table: dict, seen_table: dict | None = None) -> None:
    """One record per (task, row, metric); the last column says which state set the table is of."""
    handle = io.StringIO(newline="")
    writer = csv.writer(handle)
    writer.writerow(["task", "row", "metric", "mean", "std", "count", "state_set"])
    for state_set, tab in (("held_out", table), (SEEN, seen_table or {})):
        for task, rows in tab.items():
            for row, cells in rows.items():
                for key, s in cells.items():
                    writer.writerow([task, row, key, repr(s["mean"]), "" if s["std"] is None else repr(s["std"]),
                                     s["count"], state_set])
    write_text_atomic(path, handle.getvalue())


def _summary(table: dict) -> dict:
    return {"table": table, "non_discriminative": {t: non_discriminative(r) for t, r in table.items()},
            "claims": {t: claims(r) for t, r in table.items()}}


def write_report(paths, out, figures: bool = True, planning=()) -> list[Path]:
    """table1.{md,csv,json} and the figures; seen-states figures go to OUT/seen/; with `planning` files
    (scripts/evaluate_planning.py), their tables after Table 1's."""
    evals = find_evals(paths)
    held, seen = by_state_set(evals)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table, seen_table = aggregate(held), aggregate(seen)
    payload = {**_summary(table), "sources": [e["_path"] for e in evals]}
    if seen:
        payload[SEEN] = _summary(seen_table)
    written = [out / "table1.md", out / "table1.csv", out / "table1.json"]
    text = markdown(table, held, seen_table, seen)
    if planning:
        from ndiv_train.evaluation.planning_report import planning_markdown, read_planning

        plans = [read_planning(p) for p in planning]
        text += "\n" + "\n".join(planning_markdown(plans))
        payload["planning"] = {data["task"]: data for data in plans}
    write_text_atomic(written[0], text)
    write_csv(written[1], table, seen_table)
    write_text_atomic(written[2], json.dumps(payload, indent=1, sort_keys=True))
    if figures:
        from ndiv_train.evaluation.figures import write_figures

        written += write_figures(held, out)
        if seen:
            (out / SEEN).mkdir(exist_ok=True)
            written += write_figures(seen, out / SEEN)
    return written
