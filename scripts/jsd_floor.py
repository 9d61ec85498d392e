"""Where a row's JSD comes from: invalid mass or the density's shape inside the valid set.

    python scripts/jsd_floor.py runs/ball-ndiv-s0/eval.json [--bandwidths 0,0.01,0.02,0.03,0.05]

A diagnostic, not a table row (specs/evaluation.md defines the table). For each test state in the
evaluation's samples file it prints, against the dense truth of that state (normalised box, 20 bins):
- every saved row's JSD, and its JSD once its invalid samples are dropped (if the two are close, the
  row's JSD comes from how its density is shaped inside the valid set, not from invalid samples);
- the `train` actions smoothed by a Gaussian kernel of each bandwidth (10,000 draws): what a model that
  only blurs its training sample would score, JSD and validity.
- for 2-D actions, where each row's JSD sits: the share from bins wholly inside the valid set, cut by its
  boundary, and wholly outside it, with the row's and the truth's mass there; the row's mass per
  component of the valid set against the truth's; and the row's JSD once its valid samples are
  reweighted to the truth's mass per component (what is left is the shape inside each component:
  if it is close to the row's JSD, the row's mistake is not how it shares mass among the components);
The samples file may keep fewer samples per row than the evaluation drew (2,000 of 10,000 in a full
run), so a row's JSD here sits a little above its table value: fewer samples, more histogram noise.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_train.evaluation import metrics
from ndiv_train.evaluation.evaluate import read_eval, samples_path
from ndiv_train.evaluation.truth import load_truth
from ndiv_train.evaluation.scoring import JSD_BINS

KERNEL_DRAWS = 10_000


def floor(eval_json, bandwidths: list[float]) -> list[dict]:
    """Per test state: {row: (JSD, JSD of its valid samples only, validity)} and {bandwidth: (JSD, validity)}."""
    ev = read_eval(eval_json)  # a folder means its eval.json; ev["_path"] is the file read
    truth = load_truth(ev["dense"])
    saved = np.load(samples_path(ev["_path"]))
    low, high = -np.ones(len(truth.low)), np.ones(len(truth.low))
    jsd = lambda a, b: metrics.jensen_shannon(a, b, low, high, JSD_BINS)
    rng = np.random.default_rng(0)
    out = []
    for s, state in enumerate(truth.states):
        dense = state.actions  # the truth half, already normalised
        rows, kernels, sizes, splits = {}, {}, {}, {}
        inside = bin_inside_fraction(truth, state) if dense.shape[1] == 2 else None
        truth_mass = component_mass(state.region, truth.denormalize(dense)) if inside is not None else None
        for row in sorted({k.split("/")[0] for k in saved.files if k.endswith(f"/{s}/actions")} - {"truth"}):
            raw = saved[f"{row}/{s}/actions"]  # an npz read: once per row
            comp = state.region.component(raw)
            valid = comp >= 0
            norm = truth.normalize(raw)
            rows[row], sizes[row] = (jsd(norm, dense), jsd(norm[valid], dense), float(valid.mean())), len(raw)
            if inside is not None:
                splits[row] = boundary_split(norm, dense, inside) | {
                    "components": component_mass(state.region, raw), "truth_components": truth_mass,
                    "reweighted": reweighted_jsd(norm, comp, dense, truth_mass)}
        if f"train/{s}/actions" in saved.files:
            train = truth.normalize(saved[f"train/{s}/actions"])
            for h in bandwidths:
                draw = train[rng.integers(0, len(train), KERNEL_DRAWS)] + h * rng.normal(size=(KERNEL_DRAWS, train.shape[1]))
                kernels[h] = (jsd(draw, dense), float((state.region.component(truth.denormalize(draw)) >= 0).mean()))
        out.append({"n": len(dense), "rows": rows, "kernels": kernels, "sizes": sizes, "splits": splits})
    return out


def bin_inside_fraction(truth, state, sub: int = 10) -> np.ndarray:
    """Per bin of the JSD grid (flat, in the metric's order): the valid fraction of its sub x sub points."""
    centres = -1.0 + (np.arange(JSD_BINS * sub) + 0.5) * 2.0 / (JSD_BINS * sub)
    a, b = np.meshgrid(centres, centres, indexing="ij")
    ok = state.region.component(truth.denormalize(np.stack([a.ravel(), b.ravel()], axis=1))) >= 0
    return ok.reshape(JSD_BINS, sub, JSD_BINS, sub).mean(axis=(1, 3)).ravel()


def boundary_split(norm: np.ndarray, dense: np.ndarray, inside: np.ndarray) -> dict:
    """{kind: (JSD share, row's mass, truth's mass)} over bins wholly inside, cut by the boundary, wholly outside."""
    p, q, term = metrics.jsd_by_bin(norm, dense, -np.ones(2), np.ones(2), JSD_BINS)
    kinds = {"inside": inside == 1.0, "boundary": (inside > 0) & (inside < 1), "outside": inside == 0.0}
    return {k: (float(term[b].sum()), float(p[b].sum()), float(q[b].sum())) for k, b in kinds.items()}


def reweighted_jsd(norm: np.ndarray, comp: np.ndarray, dense: np.ndarray, truth_mass: np.ndarray) -> float:
    """JSD against the truth of the mixture sum_k truth_mass[k] * histogram(the row's samples in component k),
    over the components the row reaches (their weights renormalised); nan if it reaches none."""
    reached = [k for k in range(len(truth_mass)) if (comp == k).any()]
    if not reached:
        return float("nan")
    box = -np.ones(2), np.ones(2)
    p = sum(truth_mass[k] * metrics.histogram(norm[comp == k], *box, JSD_BINS) for k in reached)
    return metrics.jsd_of_histograms(p / p.sum(), metrics.histogram(dense, *box, JSD_BINS))


def component_mass(region, raw: np.ndarray) -> np.ndarray:
    """The fraction of `raw` (physical units) in each component of the region."""
    comp = region.component(raw)
    return np.bincount(comp[comp >= 0], minlength=region.num_components) / len(raw)


def print_floor(states: list[dict]) -> None:
    for s, st in enumerate(states):
        print(f"state {s}: dense truth n = {st['n']}")
        for row, (j, jv, v) in st["rows"].items():
            print(f"  {row:16s} n = {st['sizes'][row]:5d}  JSD {j:.3f}  valid only {jv:.3f}  validity {v:.3f}")
        for row, split in st["splits"].items():
            parts = "  ".join(f"{k} {split[k][0]:.3f} (mass {split[k][1]:.3f} vs {split[k][2]:.3f})"
                              for k in ("inside", "boundary", "outside"))
            mass = " ".join(f"{a:.3f}/{b:.3f}" for a, b in zip(split["components"], split["truth_components"]))
            print(f"  {row:16s} JSD by bins: {parts};  mass per component (row/truth): {mass};  "
                  f"JSD at the truth's masses {split['reweighted']:.3f}")
        for h, (j, v) in st["kernels"].items():
            print(f"  train, kernel h = {h:<5g} JSD {j:.3f}  validity {v:.3f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("eval_json", help="an eval.json (or its run folder) with its _samples.npz beside it")
    parser.add_argument("--bandwidths", default="0,0.01,0.02,0.03,0.05", help="kernel std in the normalised box")
    args = parser.parse_args(argv)
    try:
        print_floor(floor(args.eval_json, [float(h) for h in args.bandwidths.split(",")]))
    except (NdivError, ValueError, OSError) as exc:
        print(f"jsd_floor: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
