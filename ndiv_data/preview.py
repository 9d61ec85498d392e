"""`ndiv-data preview`: state images with actions as arrows, and scatters like the seed's Fig. 2."""
from __future__ import annotations

import numpy as np

from ndiv_data import render
from ndiv_data.io.reader import NdivDataset
from ndiv_data.io.verify import verify

PANEL = 256
ARROWS_PER_STATE = 60


def component_colors(component: np.ndarray | None, n: int) -> np.ndarray:
    if component is None:
        return np.tile(np.array([[0, 90, 200]], np.uint8), (n, 1))
    return render.component_colors(component)


def action_panels(normalized: np.ndarray, colors: np.ndarray, names) -> list[np.ndarray]:
    """One scatter per consecutive pair of action dims, in the normalised [-1, 1] box."""
    dims = normalized.shape[1]
    pairs = [(0, 1)] if dims == 2 else [(k, k + 1) for k in range(dims - 1)]
    return [render.scatter_panel(normalized[:, [a, b]], [-1, -1], [1, 1], PANEL, colors,
                                 f"actions ({len(normalized)})", (f"x: {names[a]}", f"y: {names[b]}"))
            for a, b in pairs]


def write_preview(path, out, max_states: int = 4) -> None:
    from ndiv_data.tasks import get_task

    verify(path)  # what is drawn is what `validate` accepts
    with NdivDataset(path) as ds:
        info = ds.info
        task = get_task(info.task, **_task_overrides(info))
        action = ds.array("action")
        state_index = ds.array("state_index")
        states = ds.array("states/state")
        images = ds.array("states/image")
        next_state = ds.array("next_state")
        component = ds.array("constraint/component") if info.has_constraint else None
        normalized = ds.normalize_action(action)
    colors = component_colors(component, len(action))
    panels = []
    for row in range(min(max_states, len(states))):
        mine = np.flatnonzero(state_index == row)[:ARROWS_PER_STATE]
        big = render.enlarge(images[row], PANEL)
        big = task.draw_actions(big, states[row], action[mine], colors[mine])
        render.put_text(big, f"state {row}", (4, 14))
        panels.append(big)
    panels += action_panels(normalized, colors, info.action_names)
    points = task.state_point(next_state)
    half = task.view_half()
    panels.append(render.scatter_panel(points, [-half, -half], [half, half], PANEL, colors,
                                       "next states (x, y), m"))
    title = f"{info.task} {info.kind}: {info.num_samples} samples" + (", colour = valid component" if component is not None else "")
    sheet = render.tile(panels, columns=min(4, len(panels)))
    header = np.full((24, sheet.shape[1], 3), 255, np.uint8)
    render.put_text(header, title, (6, 16), 0.5)
    render.write_png(out, np.concatenate([header, sheet]))


def _task_overrides(info) -> dict:
    """Simulation parameters as recorded in the file, so the preview draws what was simulated."""
    return dict(info.sim_params)
