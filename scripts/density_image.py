"""The action density of trained runs beside the dense truth, as a fine 2-D histogram image.

    python scripts/density_image.py runs/ball-ndiv-s0 [RUN ...] --dense data/ball/dense.h5 --out density.png

A diagnostic, not a paper figure (the report draws those). For one test state of a task with 2-D
actions, each panel is the histogram of n actions on a bins x bins grid over the normalised box: the
truth first, then each run's samples, all on the truth's colour scale (viridis, clipped at 1.3x the
truth's fullest bin), so excess density shows as bright lines or spots and missing mass as gaps.
It shows what the 20-bin JSD only sums up: where a generator piles its mass.
"""
from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np

from ndiv_data.errors import NdivError
from ndiv_train.evaluation.truth import load_truth
from ndiv_train.sample import load_run


def histogram(actions: np.ndarray, bins: int) -> np.ndarray:
    """(bins, bins) counts over [-1, 1]^2, image orientation: the first action dim left to right, the second upwards."""
    counts = np.histogram2d(actions[:, 0], actions[:, 1], bins=bins, range=[[-1, 1], [-1, 1]])[0]
    return counts.T[::-1]


def panels(runs: list[str], dense, state_row: int, n: int, bins: int, seed: int) -> list[np.ndarray]:
    truth = load_truth(dense, n=n)
    if len(truth.low) != 2:
        raise NdivError(f"{dense}: the actions are {len(truth.low)}-D, this image needs 2-D actions")
    if not 0 <= state_row < len(truth.states):
        raise NdivError(f"--state must be 0..{len(truth.states) - 1}, got {state_row}")
    st = truth.states[state_row]
    out = [histogram(st.actions, bins)]
    for path in runs:
        run = load_run(path)
        out.append(histogram(run.sample_actions(st.state[None].astype(np.float32), st.image[None], n, rng=seed)[0], bins))
    return out


def image(hists: list[np.ndarray], scale: int = 3) -> np.ndarray:
    top = 1.3 * hists[0].max()
    tiles = [np.pad(np.clip(h / top, 0, 1), 2, constant_values=1.0) for h in hists]
    grey = (np.concatenate(tiles, axis=1) * 255).astype(np.uint8)
    big = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    return cv2.applyColorMap(big, cv2.COLORMAP_VIRIDIS)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders (ndiv-train fit --out)")
    parser.add_argument("--dense", required=True, help="the task's dense.h5")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--state", type=int, default=0, help="test state (row of the dense file's states)")
    parser.add_argument("--n", type=int, default=10_000, help="samples per panel")
    parser.add_argument("--bins", type=int, default=100, help="bins per dimension")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        picture = image(panels(args.runs, args.dense, args.state, args.n, args.bins, args.seed))
    except (NdivError, ValueError, OSError) as exc:
        print(f"density_image: error: {exc}", file=sys.stderr)
        return 2
    if not cv2.imwrite(args.out, picture):
        print(f"density_image: error: could not write {args.out} (use a .png name in an existing folder)", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: truth, then {', '.join(args.runs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
