"""Action proposals for a goal: which actions, here, would get me there? (docs/planning.md)

    from ndiv_train.sample import load_run
    from ndiv_train.plan import Goal, propose
    run = load_run("runs/roller-ndiv-s0")
    states, images, _ = run.load_states("data/roller/dense.h5", [0])
    best = propose(run, states[0], images[0], Goal(target, fields=("position",)), m=1000, k=5)
    best.actions          # (k, A) physical units, best first; best.predicted: F's next states

G decodes m candidate actions at the state, F predicts each one's next state, and the candidates are
ranked by their predicted distance to the goal (goals.py: distance / tolerance) and their plausibility:
the key is ratio - weight * plausibility, where plausibility is D's score (where the run has a
discriminator) minus G's latent stretch at the candidate (log |dG/dz|: large where G crosses from one
mode to another, the gaps between valid cells), each standardised over the candidates. Of two candidates
predicted equally near the goal, the one more like the training actions comes first. By default the
m candidates come from a search in G's latent space (search_candidates: each round draws around the
best latents so far, so the budget is spent near the goal and on G's manifold of plausible actions);
search = "sample" draws all m from the prior at once. The first proposal is the best-ranked candidate;
each next one is another way to the goal (pick): the best-ranked candidate that F also predicts at the
goal, as plausible as the top quarter of the candidates predicted at it (FLOOR) and at least
`separation` (normalised action box [-1, 1]) from the proposals so far, the separation halved while
none is that far. Where the goal has several ways the k proposals spread over them; where it has one
(the ball's rest position) they are its plausible neighbours, not actions in the gaps between the
valid cells (ball, held-out goals: every one of 5 valid for 0.972 of them, 0.768 without the
floor on other goals; docs/results.md, "Planning").
Everything here is the trainer's: it runs without Warp. Checking proposals in the simulator is
`ndiv-train propose --verify` (the command composes this with ndiv_data's simulators).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_train.plan.goals import Goal, goal_distance

SEARCHES = ("latent", "sample")
SEPARATION = 0.1  # the default least distance between two proposals, normalised action box
FLOOR = 0.75  # alternatives: as plausible as the top quarter of those predicted at the goal (pick, docs/planning.md)
HALVINGS = 3  # pick halves the separation up to 3 times to find another way to the goal
WEIGHT = 0.15  # plausibility against the distance ratio (chosen on seen states: docs/planning.md)
STEP = 1e-2  # the latent step of latent_stretch's finite differences
ROUNDS = 4  # rounds of the latent search (search_candidates)
SPREAD = 0.1  # its first round's spread around the best latents (U(0,1) units)


@dataclass
class Candidates:
    """m candidate actions at one state, with what the run predicts of them."""

    normalized: np.ndarray  # (m, A) in [-1, 1]
    predicted: np.ndarray  # (m, S) F's next states, physical units
    plausibility: np.ndarray | None  # (m,) D's scores (None: the run has no D)
    z: np.ndarray | None = None  # (m, latent) the latents G decoded (None: actions given, not drawn)
    eps: np.ndarray | None = None  # (m, feature) the conditioning noise G read (None: none)
    stretch: np.ndarray | None = None  # (m,) log |dG/dz| at z (None: actions given)

    def __len__(self) -> int:
        return len(self.normalized)

    def head(self, m: int) -> "Candidates":
        """The first m candidates (a smaller budget of the same draw)."""
        cut = lambda x: None if x is None else x[:m]  # noqa: E731
        return Candidates(self.normalized[:m], self.predicted[:m], cut(self.plausibility), cut(self.z), cut(self.eps),
                          cut(self.stretch))

    def score(self) -> np.ndarray | None:
        """Plausibility (m,): standardised D score minus standardised latent stretch, of what the run has."""
        parts = [_standard(self.plausibility), None if self.stretch is None else -_standard(self.stretch)]
        parts = [p for p in parts if p is not None]
        return sum(parts) if parts else None


def _standard(x: np.ndarray | None) -> np.ndarray | None:
    if x is None:
        return None
    x = np.asarray(x, np.float64)
    return (x - x.mean()) / max(float(x.std()), 1e-12)


def _one(state, image) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(state, np.float32)[None], np.asarray(image, np.uint8)[None]


def draw_candidates(run, state, image, m: int, rng=0) -> Candidates:
    """m actions sampled from the run's G at one state (z, then the conditioning noise, from `rng`)."""
    if m < 1:
        raise NdivError(f"the candidate budget must be at least 1, got {m}")
    rng = np.random.default_rng(rng)
    return decode_candidates(run, state, image, run.draw_latents(1, m, rng)[0], rng)


def latent_stretch(run, states, images, z, eps, actions, h: float = STEP, feature=None) -> np.ndarray:
    """(m,) log of |dG/dz|'s Frobenius norm at each latent (forward differences of step h over the
    continuous latent dims; the one-hot codes are not differentiated)."""
    columns = []
    for i in range(run.config.latent_dim):
        moved = z.copy()
        moved[..., i] += h
        decoded = run.sample_actions(states, images, z.shape[1], z=moved, eps=eps, feature=feature)
        columns.append((decoded - actions)[0] / h)
    return np.log(np.sqrt(sum((c ** 2).sum(-1) for c in columns)) + 1e-9)


def concat(parts: list[Candidates]) -> Candidates:
    """The candidates of several draws, in order."""
    cat = lambda xs: None if xs[0] is None else np.concatenate(xs)  # noqa: E731
    return Candidates(*(cat([getattr(c, f) for c in parts]) for f in
                        ("normalized", "predicted", "plausibility", "z", "eps", "stretch")))


def decode_candidates(run, state, image, z: np.ndarray, rng) -> Candidates:
    """Candidates from given latents (m, latent): G's actions (the conditioning noise drawn from rng)."""
    states, images = _one(state, image)
    z = np.asarray(z, np.float32)[None]
    feature = run.conditioning(states, images)  # once for every decode at this state
    eps = None
    if run.sampling_noise > 0:
        eps = rng.standard_normal((1, z.shape[1], feature.shape[-1])).astype(np.float32)
    normalized = run.sample_actions(states, images, z.shape[1], z=z, eps=eps, feature=feature)
    cands = score_actions(run, state, image, normalized[0], feature)
    cands.z, cands.eps = z[0], None if eps is None else eps[0]
    cands.stretch = latent_stretch(run, states, images, z, eps, normalized, feature=feature)
    return cands


def search_candidates(run, state, image, goal: Goal, m: int, rng=0, rounds: int = ROUNDS,
                      weight: float = WEIGHT) -> Candidates:
    """m candidates found by a search in G's latent space (the cross-entropy method): a quarter drawn from
    the prior, then each round draws around the best tenth so far (ranked as pick() ranks them), with a
    spread of SPREAD / round in the continuous latent dims (codes kept); all m candidates are returned."""
    if m < 1:
        raise NdivError(f"the candidate budget must be at least 1, got {m}")
    rng = np.random.default_rng(rng)
    rounds = max(1, min(rounds, m))
    sizes = [m // rounds + (1 if r < m % rounds else 0) for r in range(rounds)]
    layout, task, dims = run.info.state_layout, run.info.task, run.config.latent_dim
    parts = [decode_candidates(run, state, image, run.draw_latents(1, sizes[0], rng)[0], rng)]
    for r, size in enumerate(sizes[1:], start=1):
        pool = concat(parts)
        key = rank_key(goal_distance(layout, task, goal, pool.predicted)["ratio"], pool.score(), weight)
        elite = pool.z[np.argsort(key, kind="stable")[: max(1, len(pool) // 10)]]
        z = elite[rng.integers(0, len(elite), size)].copy()
        z[:, :dims] += SPREAD / r * rng.standard_normal((size, dims))
        if run.latent_prior == "uniform":
            z[:, :dims] = np.clip(z[:, :dims], 0.0, 1.0)
        parts.append(decode_candidates(run, state, image, z, rng))
    return concat(parts)


def score_actions(run, state, image, normalized, feature=None) -> Candidates:
    """Candidates from given normalised actions (m, A): the training actions, uniform ones, any
    (`feature`: the state's conditioning, when the caller has it)."""
    states, images = _one(state, image)
    normalized = np.asarray(normalized, np.float32).reshape(1, -1, run.info.action_dim)
    predicted = run.predict_next_state(states, images, normalized)[0]
    plaus = run.plausibility(states, images, normalized, feature)
    return Candidates(normalized[0], predicted, None if plaus is None else plaus[0])


def rank_key(ratio: np.ndarray, plausibility: np.ndarray | None = None, weight: float = WEIGHT) -> np.ndarray:
    """What the candidates are ranked by (ascending): ratio - weight * plausibility (Candidates.score)."""
    if plausibility is None or weight == 0 or len(ratio) < 2:
        return np.asarray(ratio, np.float64)
    return ratio - weight * np.asarray(plausibility, np.float64)


def pick(ratio: np.ndarray, normalized: np.ndarray, k: int, separation: float = SEPARATION,
         plausibility: np.ndarray | None = None, weight: float = WEIGHT, floor: float = FLOOR) -> np.ndarray:
    """Indices of the k proposals, best first. The first is the best-ranked candidate (rank_key). Each
    next one is another way to the goal: the best-ranked candidate predicted at it (ratio <= 1), at least
    as plausible as the `floor` quantile of the candidates predicted at it (of all of them when fewer
    than two are), and at least `separation` from every proposal so far, the separation halved up to
    HALVINGS times while none is that far. When no such candidate is predicted at the goal, the
    best-ranked plausible one `separation` away comes next, then the best-ranked plausible one, then
    the best-ranked one left."""
    if k < 1:
        raise NdivError(f"k must be at least 1, got {k}")
    if weight < 0:
        raise NdivError(f"the plausibility weight must be >= 0, got {weight}")
    if not 0.0 <= floor < 1.0:
        raise NdivError(f"the plausibility floor is a quantile in [0, 1), got {floor}")
    key = rank_key(ratio, plausibility, weight)
    plausible = np.ones(len(key), bool)
    at_goal = np.asarray(ratio) <= 1.0
    if plausibility is not None and floor > 0 and len(key) > 1:
        plausibility = np.asarray(plausibility)
        among = plausibility[at_goal] if at_goal.sum() > 1 else plausibility
        plausible = plausibility >= np.quantile(among, floor)
    free = np.ones(len(key), bool)
    nearest = np.full(len(key), np.inf)  # distance to the nearest proposal so far
    chosen: list[int] = []
    while len(chosen) < min(k, len(key)):
        tiers = [free]  # the first proposal: the best-ranked candidate
        if chosen:
            tiers = [free & plausible & at_goal & (nearest >= separation * 0.5 ** h) for h in range(HALVINGS + 1)]
            tiers += [free & plausible & (nearest >= separation), free & plausible, free]
        idx = np.flatnonzero(next(t for t in tiers if t.any()))
        nxt = int(idx[np.argmin(key[idx])])  # the best-ranked of the tier (ties: the first)
        chosen.append(nxt)
        free[nxt] = False
        nearest = np.minimum(nearest, np.linalg.norm(normalized - normalized[nxt], axis=1))
    return np.array(chosen, np.int64)


@dataclass
class Proposals:
    """The k proposals for a goal, best first."""

    normalized: np.ndarray  # (k, A)
    actions: np.ndarray  # (k, A) physical units
    predicted: np.ndarray  # (k, S) F's next states, physical units
    distance: dict  # {pos_cm, angle_deg, ratio}: (k,) each, predicted distance to the goal
    plausibility: np.ndarray | None  # (k,) D's scores
    z: np.ndarray | None  # (k, latent) the latents (None for given actions)
    eps: np.ndarray | None  # (k, feature) the conditioning noise
    candidates: int  # m


def propose_from(run, cands: Candidates, goal: Goal, k: int = 5, separation: float = SEPARATION,
                 weight: float = WEIGHT, floor: float = FLOOR) -> Proposals:
    """The k proposals among given candidates."""
    layout = run.info.state_layout
    dist = goal_distance(layout, run.info.task, goal.check(layout), cands.predicted)
    idx = pick(dist["ratio"], cands.normalized, k, separation, cands.score(), weight, floor)
    take = lambda x: None if x is None else x[idx]  # noqa: E731
    return Proposals(cands.normalized[idx], run.denormalize(cands.normalized[idx]), cands.predicted[idx],
                     {key: v[idx] for key, v in dist.items()}, take(cands.plausibility), take(cands.z),
                     take(cands.eps), len(cands))


def propose(run, state, image, goal: Goal, m: int = 1000, k: int = 5, rng=0, separation: float = SEPARATION,
            weight: float = WEIGHT, search: str = "latent", floor: float = FLOOR) -> Proposals:
    """The k best diverse of m actions G decodes at the state, by F's predicted distance to the goal:
    found by the latent search (search = "latent", the default) or drawn from the prior ("sample")."""
    if search not in SEARCHES:
        raise NdivError(f"search must be one of {', '.join(SEARCHES)}, got {search!r}")
    if search == "latent":
        cands = search_candidates(run, state, image, goal.check(run.info.state_layout), m, rng, weight=weight)
    else:
        cands = draw_candidates(run, state, image, m, rng)
    return propose_from(run, cands, goal, k, separation, weight, floor)


def interpolate(run, state, image, a: Proposals, i: int, j: int, steps: int = 9) -> dict:
    """The actions G decodes along the straight latent path from proposal i to proposal j of `a`
    (the conditioning noise interpolated with it), `steps` points with both ends: {t, normalized,
    actions, predicted, plausibility}. The ends decode to the two proposals themselves."""
    if a.z is None:
        raise NdivError("these proposals were given actions, not drawn from G: they have no latent path")
    if steps < 2:
        raise NdivError(f"an interpolation needs at least 2 steps, got {steps}")
    for name, p in (("from", i), ("to", j)):
        if not 0 <= p < len(a.z):
            raise NdivError(f"proposal {p} ({name}) is out of range: there are {len(a.z)}")
    t = np.linspace(0.0, 1.0, steps)[:, None]
    z = ((1 - t) * a.z[i] + t * a.z[j]).astype(np.float32)[None]
    eps = None if a.eps is None else ((1 - t) * a.eps[i] + t * a.eps[j]).astype(np.float32)[None]
    states, images = _one(state, image)
    normalized = run.sample_actions(states, images, steps, z=z, eps=eps)[0]
    scored = score_actions(run, state, image, normalized)
    return {"t": t[:, 0], "normalized": normalized, "actions": run.denormalize(normalized),
            "predicted": scored.predicted, "plausibility": scored.plausibility}
