"""The planning tables of the report: success@1 / success@k per budget M, mean ± std over seeds, from the
planning-TASK.json files of scripts/evaluate_planning.py, with each method compared to the strongest
other row (the best baseline, `random`, `replay`) and to the `oracle` ceiling."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ndiv_data.errors import NdivError

ORDER = ("vae", "vae+search", "gan", "gan+search", "ndiv", "ndiv+search", "random", "replay", "oracle")
BASELINES = ("vae", "gan")
ORACLE_GAP = 0.15  # success@k within this of the oracle's counts as near the ceiling (issue target)


def _forward_note(data: dict) -> str:
    """How F ranked the candidates, where it was not each run's own F reading the image."""
    notes = []
    current = data.get("f_current", "read")
    if current == "given":
        notes.append("F given the test state (not reading the image)")
    elif current == "fitted":
        notes.append("F's read-out of the rope fitted to the image, on the task's drawing (the image alone)")
    if data.get("f_plain"):
        notes.append("F's chain net on the push alone (not the mean over the push's four images)")
    if data.get("f_runs"):
        whose = "the mean of the F of " if data.get("f_mean") else "the F of "
        notes.append("every row ranked by " + whose + ", ".join(f"`{p}`" for p in data["f_runs"]))
    return "".join(f"; {n}" for n in notes)


def read_planning(path) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise NdivError(f"cannot read the planning file {path}: {exc}") from None
    if "rows" not in data or "budgets" not in data:
        raise NdivError(f"{path} is not a planning file (scripts/evaluate_planning.py writes them)")
    return data


def _stats(seeds: list[dict], m: str, key: str) -> tuple[float, float | None] | None:
    """(mean, std over seeds) of one score at budget m; None where the row has no such budget."""
    if m not in seeds[0]:
        return None
    v = [s[m][key] for s in seeds]
    return float(np.mean(v)), (float(np.std(v, ddof=1)) if len(v) > 1 else None)


def _cell(stat) -> str:
    if stat is None:
        return "–"
    mean, std = stat
    return f"{mean:.3f}" if std is None else f"{mean:.3f} ± {std:.3f}"


def planning_claims(data: dict) -> list[str]:
    """ndiv (each of its rows) against the strongest row of another method or reference at each budget,
    on success@1 and success@k, and its gap to the oracle."""
    rows, k = data["rows"], data["k"]
    out = []
    for ours in [r for r in ("ndiv", "ndiv+search") if r in rows]:
        for m in map(str, data["budgets"]):
            if _stats(rows[ours], m, "success@1") is None:
                continue
            parts = []
            for key, label in (("success@1", "success@1"), ("success@k", f"success@{k}")):
                mine = _stats(rows[ours], m, key)[0]
                others = {r: _stats(rows[r], m, key)[0] for r in rows
                          if not r.startswith("ndiv") and r != "oracle" and _stats(rows[r], m, key) is not None}
                best = max(others, key=others.get)
                verdict = "ahead of" if mine > others[best] else "NOT ahead of"
                parts.append(f"{label} {mine:.3f} {verdict} the best other row ({best} {others[best]:.3f})")
            gap = _stats(rows["oracle"], m, "success@k")[0] - _stats(rows[ours], m, "success@k")[0]
            near = "within" if gap <= ORACLE_GAP else "NOT within"
            parts.append(f"{near} {ORACLE_GAP} of the oracle on success@{k} (gap {gap:.3f})")
            out.append(f"M = {int(m):,}: {ours} " + "; ".join(parts))
    return out


def planning_markdown(planning: list[dict]) -> list[str]:
    """The report's planning section, one table per planning file (task), as read_planning reads it."""
    out = ["# Planning (action proposals for a goal)", "",
           "Protocol: specs/evaluation.md, section 8. Per held-out state, goals drawn from the truth's valid outcomes; "
           "each row's k proposals of M candidates simulated; a success is a valid action whose outcome lies within "
           "the tolerance. Rows ROW+search find their M candidates by the latent search (one search per goal; "
           "budgets up to 1,000), the others draw them once per state. Mean ± std over seeds (`oracle` has one draw).",
           ""]
    for data in planning:
        rows, k = data["rows"], data["k"]
        units = (("pos_cm", "cm"), ("angle_deg", "deg"))
        tol = " and ".join(f"{data['tolerance'][key]:g} {unit}" for key, unit in units if key in data["tolerance"])
        out += [f"## {data['task']}", "",
                f"{data['num_states']} states x {data['goals_per_state']} goals, k = {k}, tolerance {tol}, "
                f"plausibility weight {data.get('weight', 0):g}, floor {data.get('floor', 0):g}, separation "
                f"{data.get('separation', 0):g}{_forward_note(data)}; success@1 / success@{k}:", ""]
        budgets = list(map(str, data["budgets"]))
        head = "| row | " + " | ".join(f"M = {int(m):,}" for m in budgets) + " |"
        names = [r for r in ORDER if r in rows] + sorted(r for r in rows if r not in ORDER)
        out += [head, "|---" * (len(budgets) + 1) + "|"]
        for row in names:
            cells = ["–" if _stats(rows[row], m, "success@1") is None else
                     f"{_cell(_stats(rows[row], m, 'success@1'))} / {_cell(_stats(rows[row], m, 'success@k'))}"
                     for m in budgets]
            out.append(f"| {row} | " + " | ".join(cells) + " |")
        out += ["", f"How often the first proposal is valid / every one of the {k} is (means over seeds):", "",
                head, "|---" * (len(budgets) + 1) + "|"]
        for row in names:
            cells = ["–" if _stats(rows[row], m, "valid@1") is None else
                     f"{_stats(rows[row], m, 'valid@1')[0]:.3f} / {_stats(rows[row], m, 'all_valid@k')[0]:.3f}"
                     for m in budgets]
            out.append(f"| {row} | " + " | ".join(cells) + " |")
        out.append("")
        out += [f"- {line}" for line in planning_claims(data)] + [""]
    return out
