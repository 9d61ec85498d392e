"""How well does a run's forward model read the CURRENT state off an image? F's own read-out, in cm / deg.

    .venv/bin/python benchmarks/probe_f_readout.py RUN DENSE [--train-states 500] [--fitted]

For a run with the residual forward model (`dynamics = residual` or `residual_action`), F's prediction
is the current state read out of the image plus the predicted motion, so its error on held-out states
is at least the read-out's. Printed: the read-out's error (evaluation/forward_error.py, physical_error)
on the held-out states of DENSE and on the first --train-states states of the run's training file that
have rows (image-only states excluded: an encoder that memorises its images reads those well and
held-out ones badly), beside no-move's error on the run's re-simulated samples when eval.json has it.
The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ndiv_data import outcomes  # noqa: E402
from ndiv_train.evaluation.forward_error import physical_error  # noqa: E402
from ndiv_train.sample.trained_run import TrainedRun, load_run  # noqa: E402


def readout_error(run: TrainedRun, path, rows=None, fitted: bool = False, drawing=None) -> dict:
    states, images, _ = TrainedRun.load_states(path, rows)
    feature = run.features(states, images, "f_enc" if "f_enc" in run.nets else "ae")
    run.drawing = drawing
    with torch.no_grad():
        estimate = run.fitted_states(images, feature) if fitted else run.nets["dyn"].read_state(feature).cpu().numpy()
    return physical_error(run.info.state_layout, estimate, states) | {"states": len(states)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("dense", type=Path)
    parser.add_argument("--train-states", type=int, default=500)
    parser.add_argument("--fitted", action="store_true",
                        help="also the held-out read-out fitted to the image (a chain: f_current = fitted), "
                             "with the soft drawing alone and refined on the task's own drawing")
    args = parser.parse_args(argv)
    run = load_run(args.run)
    if run.config.dynamics == "direct":
        print(f"error: {args.run} uses dynamics = direct: its F reads no current state", file=sys.stderr)
        return 2
    out = {"run": str(args.run), "f_encoder": run.config.f_encoder, "f_width": run.config.f_width,
           "held_out": readout_error(run, args.dense),
           "train": readout_error(run, run.data_path, np.arange(min(args.train_states, run.info.acting_states)))}
    if args.fitted:
        out["held_out_fitted_soft"] = readout_error(run, args.dense, fitted=True)
        out["held_out_fitted"] = readout_error(run, args.dense, fitted=True, drawing=outcomes.drawing(run.data_path))
    evaluation = args.run / "eval.json"
    if evaluation.exists():
        rows = json.loads(evaluation.read_text())["rows"]
        out["eval"] = {name: {k: v for k, v in row.items() if k.startswith(("fwd_", "nomove_"))}
                       for name, row in rows.items() if "fwd_pos_cm" in row}
    for part in ("held_out", "train", "held_out_fitted_soft", "held_out_fitted")[:4 if args.fitted else 2]:
        print(part, ", ".join(f"{k} {v:.2f}" for k, v in out[part].items() if isinstance(v, float)))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
