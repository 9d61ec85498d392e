"""Figures 2 and 3 of the report, drawn with OpenCV through ndiv_data.render (no Warp here).

Fig. 2: per task, the true valid actions and reachable next states beside each method's samples
(first test state, lowest seed). Fig. 3: the state image with sampled actions as arrows, per method.
Arrows follow the task's own geometry (`Task.draw_actions`), and tasks import Warp, so Fig. 3 is drawn
by a child Python process; ndiv_train itself never imports Warp.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from ndiv_data import render
from ndiv_data.io.reader import NdivDataset
from ndiv_train.evaluation.evaluate import samples_path
from ndiv_train.evaluation.truth import StateFrame

PANEL = 256
ARROWS = 40

DRAW_CHILD = """
import json, sys
import numpy as np
from ndiv_data.tasks import get_task
args = json.loads(sys.argv[1])
data = np.load(args["inp"])
try:
    task = get_task(args["task"], **args["params"])
except TypeError:
    task = get_task(args["task"])
out = {k: task.draw_actions(data[k + "/image"], data[k + "/state"], data[k + "/actions"], data[k + "/colors"])
       for k in args["keys"]}
np.savez(args["out"], **out)
"""


def _component_colors(region, actions: np.ndarray) -> np.ndarray:
    return render.component_colors(region.component(actions))


def _first_evals(evals: list[dict], task: str) -> dict:
    """method -> the lowest-seed evaluation of that method for `task`."""
    chosen = {}
    for ev in sorted((e for e in evals if e["task"] == task), key=lambda e: e["seed"]):
        chosen.setdefault(ev.get("method", "?"), ev)
    return chosen


def _method_rows(chosen: dict) -> list[tuple[str, dict, str]]:
    """(row name, its eval, its samples key prefix) for every method row, extra rows included."""
    out = []
    for method, ev in chosen.items():
        for row in ev["rows"]:
            if row == method or row.startswith(f"{method}+"):
                out.append((row, ev, row))
    return out


def fig2(task: str, evals: list[dict]) -> np.ndarray | None:
    chosen = _first_evals(evals, task)
    if not chosen:
        return None
    first = next(iter(chosen.values()))
    with NdivDataset(first["dense"]) as ds:
        low, high = ds.info.action_low, ds.info.action_high
        region = ds.constraint(0)
        names = ds.info.action_names
    data = np.load(samples_path(first["_path"]))
    truth_a, truth_s = data["truth/0/actions"], data["truth/0/next"]
    frame = StateFrame.fit(truth_s)
    top = [render.scatter_panel(truth_a[:, :2], low[:2], high[:2], PANEL, _component_colors(region, truth_a),
                                "truth: valid actions", names[:2])]
    bottom = [render.scatter_panel(frame.features(truth_s)[:, :2], frame.low[:2], frame.high[:2], PANEL,
                                   title="truth: next states")]
    for row, ev, key in _method_rows(chosen):
        d = np.load(samples_path(ev["_path"]))
        a = d[f"{key}/0/actions"]
        top.append(render.scatter_panel(a[:, :2], low[:2], high[:2], PANEL, _component_colors(region, a),
                                        f"{row} (seed {ev['seed']})", names[:2]))
        if f"{key}/0/next" in d:
            bottom.append(render.scatter_panel(frame.features(d[f"{key}/0/next"])[:, :2], frame.low[:2],
                                               frame.high[:2], PANEL, title=f"{row}: predicted next"))
        else:
            bottom.append(render.scatter_panel(np.zeros((0, 2)), [0, 0], [1, 1], PANEL, title=f"{row}: no next states"))
    return render.tile(top + bottom, columns=len(top))


def fig3(task: str, evals: list[dict]) -> np.ndarray | None:
    chosen = _first_evals(evals, task)
    if not chosen:
        return None
    first = next(iter(chosen.values()))
    with NdivDataset(first["dense"]) as ds:
        region, params = ds.constraint(0), ds.info.sim_params
    base = np.load(samples_path(first["_path"]))
    image = cv2.resize(base["state/0/image"], (PANEL, PANEL), interpolation=cv2.INTER_LINEAR)
    rows = [("truth", base["truth/0/actions"])]
    rows += [(row, np.load(samples_path(ev["_path"]))[f"{key}/0/actions"]) for row, ev, key in _method_rows(chosen)]
    payload = {}
    for k, (name, actions) in enumerate(rows):
        pick = actions[np.linspace(0, len(actions) - 1, min(ARROWS, len(actions))).astype(int)]
        payload.update({f"p{k}/image": image, f"p{k}/state": base["state/0/state"], f"p{k}/actions": pick,
                        f"p{k}/colors": _component_colors(region, pick)})
    drawn = _draw_in_child(task, params, payload, [f"p{k}" for k in range(len(rows))])
    panels = []
    for k, (name, _) in enumerate(rows):
        panel = drawn[f"p{k}"].copy()
        render.put_text(panel, name, (4, 14))
        panels.append(panel)
    return render.tile(panels, columns=len(panels))


def _draw_in_child(task: str, params: dict, payload: dict, keys: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        inp, out = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(inp, **payload)
        args = json.dumps({"inp": str(inp), "out": str(out), "task": task, "params": params, "keys": keys})
        done = subprocess.run([sys.executable, "-c", DRAW_CHILD, args], capture_output=True, text=True)
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"drawing {task} arrows failed: {last}")
        with np.load(out) as d:
            return {k: d[k] for k in keys}


def write_figures(evals: list[dict], out: Path) -> list[Path]:
    written = []
    for task in sorted({e["task"] for e in evals}):
        for name, draw in (("fig2", fig2), ("fig3", fig3)):
            try:
                image = draw(task, evals)
            except (RuntimeError, OSError, KeyError) as exc:
                print(f"warning: {name} of {task} not drawn ({exc})", file=sys.stderr)
                continue
            if image is not None:
                path = out / f"{name}_{task}.png"
                render.write_png(path, image)
                written.append(path)
    return written
