"""The planning evaluation (specs/evaluation.md, section 8): can a run's proposals reach a goal?

Per test state of a dense file, `goals` goals are drawn from the truth half's next states whose actions
are valid and whose outcomes are within the limits (every goal is reachable). For each row and budget M
the k proposals (plan/propose.py: ranked by predicted distance to the goal, picked `separation` apart)
are simulated; a proposal succeeds when its action is valid (cell and outcome limits) and its simulated
next state lies within the goal's tolerance. success@1: the first proposal succeeds; success@k: any of
the k does; all_valid@k: every one of the k is valid. The rows:
- each trained run: M actions from its G, ranked by its F;
- `random`: M actions uniform in the box, ranked by the F of the reference run (the ndiv run of the
  same seed); `replay`: the sparse file's training actions (a random M of them; all when M exceeds
  their number), ranked by that F;
- `oracle`: M of the truth's other half (valid actions of this state) ranked by their true next
  states: the ceiling (M capped at that half's size).
One draw of candidates serves every goal and budget (the first M of the largest), so budgets are nested.
The simulator is passed in (`simulate`, `outcome_valid`: ndiv_data's, from the command), so this module
runs without Warp.
"""
from __future__ import annotations

import time

import numpy as np

from ndiv_train.evaluation.truth import Truth
from ndiv_train.plan.goals import Goal, goal_distance
from ndiv_train.plan.propose import (FLOOR, SEPARATION, WEIGHT, Candidates, draw_candidates, pick, score_actions,
                                     search_candidates)

BUDGETS = (10, 100, 1000, 10000)
GOALS = 20  # per test state
SINGLE_STATE_GOALS = 200  # for a task with one test state (ball)
K = 5
REFERENCE_ROWS = ("random", "replay", "oracle")
SEARCH_BUDGETS = (100, 1000)  # budgets of the latent-search rows (one search per goal: 10,000 costs too much)
SEARCH_SUFFIX = "+search"


def draw_goals(truth: Truth, state, outcome_valid, count: int, rng) -> np.ndarray:
    """Indices of `count` truth-half rows whose outcome is within the limits (their actions are valid)."""
    actions = truth.denormalize(state.actions)
    ok = np.flatnonzero(np.asarray(outcome_valid(state.state, actions, state.next_states), bool) & (state.labels >= 0))
    return rng.choice(ok, size=min(count, len(ok)), replace=False)


def _picks(layout, task, goals: list[Goal], cands: Candidates, budgets, k: int, separation: float,
           weight: float, floor: float) -> dict:
    """(M, goal index) -> candidate indices of the k proposals."""
    out = {}
    for m in budgets:
        sub = cands.head(m)
        for g, goal in enumerate(goals):
            ratio = goal_distance(layout, task, goal, sub.predicted)["ratio"]
            out[m, g] = pick(ratio, sub.normalized, k, separation, sub.score(), weight, floor)
    return out


def _score(picks: dict, ratios: np.ndarray, valid: np.ndarray, budgets, n_goals: int) -> dict:
    """{M: {success@1, success@k, all_valid@k}} from each picked candidate's true ratio per goal (G, C)
    and validity (C,)."""
    out = {}
    for m in budgets:
        s1, sk, av, v1 = [], [], [], []
        for g in range(n_goals):
            idx = picks[m, g]
            hit = valid[idx] & (ratios[g, idx] <= 1.0)
            s1.append(bool(hit[0]))
            sk.append(bool(hit.any()))
            av.append(bool(valid[idx].all()))
            v1.append(bool(valid[idx[0]]))
        out[m] = {"success@1": float(np.mean(s1)), "success@k": float(np.mean(sk)), "all_valid@k": float(np.mean(av)),
                  "valid@1": float(np.mean(v1))}
    return out


def _valid(state, actions: np.ndarray, next_states: np.ndarray, outcome_valid) -> np.ndarray:
    """(n,) bool: physical actions in a valid cell of the state and their outcomes within the limits."""
    cell = state.region.component(actions) >= 0
    return cell & np.asarray(outcome_valid(state.state, actions, next_states), bool)


def _simulate_picks(truth, state, cands, picks, goals, layout, simulate, outcome_valid):
    """The true ratio to every goal (G, C) and validity (C,) of the picked candidates (others: unused)."""
    used = np.unique(np.concatenate(list(picks.values())))
    actions = truth.denormalize(cands.normalized[used])
    nxt = np.asarray(simulate(state.state, actions), np.float64)
    ratios = np.full((len(goals), len(cands)), np.inf)
    valid = np.zeros(len(cands), bool)
    valid[used] = _valid(state, actions, nxt, outcome_valid)
    for g, goal in enumerate(goals):
        ratios[g, used] = goal_distance(layout, truth.task, goal, nxt)["ratio"]
    return ratios, valid


def score_proposals(truth, state, goals, layout, proposals: list, simulate, outcome_valid) -> dict:
    """_score's figures (success@1, success@k, all_valid@k, valid@1) of each goal's own proposals
    (proposals[g]: normalised actions), every goal's simulated in one call."""
    acts = truth.denormalize(np.concatenate(proposals))
    nxt = np.asarray(simulate(state.state, acts), np.float64)
    starts = np.cumsum([0] + [len(p) for p in proposals])
    ratios = np.full((len(goals), len(acts)), np.inf)
    picks = {}
    for g, goal in enumerate(goals):
        picks[0, g] = np.arange(starts[g], starts[g + 1])
        ratios[g, picks[0, g]] = goal_distance(layout, truth.task, goal, nxt[picks[0, g]])["ratio"]
    return _score(picks, ratios, _valid(state, acts, nxt, outcome_valid), [0], len(goals))[0]


def _search(truth, state, run, goals, layout, simulate, outcome_valid, budgets, k, separation, weight, floor,
            rng) -> dict:
    """{M: scores} of the latent search (plan/propose.py, search_candidates): one search per goal and M,
    scored by score_proposals (each goal's own proposals only)."""
    out = {}
    for m in budgets:
        proposals = []
        for goal in goals:
            cands = search_candidates(run, state.state, state.image, goal, m, rng, weight=weight)
            ratio = goal_distance(layout, truth.task, goal, cands.predicted)["ratio"]
            proposals.append(cands.normalized[pick(ratio, cands.normalized, k, separation, cands.score(), weight,
                                                   floor)])
        out[m] = score_proposals(truth, state, goals, layout, proposals, simulate, outcome_valid)
    return out


def _oracle(truth, state, goals, layout, outcome_valid, budgets, k, separation) -> dict:
    m_max = len(state.oracle_actions)
    actions = truth.denormalize(state.oracle_actions)
    nxt = state.oracle_next
    valid = _valid(state, actions, nxt, outcome_valid)
    cands = Candidates(state.oracle_actions.astype(np.float32), nxt, None)
    capped = [min(m, m_max) for m in budgets]
    picks = {}
    ratios = np.stack([goal_distance(layout, truth.task, goal, nxt)["ratio"] for goal in goals])
    for m, mc in zip(budgets, capped):
        for g in range(len(goals)):
            picks[m, g] = pick(ratios[g, :mc], cands.normalized[:mc], k, separation)
    return _score(picks, ratios, valid, budgets, len(goals))


def evaluate_planning(truth: Truth, runs: dict, reference_runs: list, replay_actions: np.ndarray, simulate,
                      outcome_valid, goals: int = GOALS, budgets=BUDGETS, k: int = K,
                      separation: float = SEPARATION, seed: int = 0, tolerance: dict | None = None,
                      weight: float = WEIGHT, search_budgets=SEARCH_BUDGETS, progress=None,
                      floor: float = FLOOR) -> dict:
    """{"rows": {name: [per-run {M: scores}]}} over the truth's states (scores averaged over states and
    goals). runs: name -> list of TrainedRun (one per seed); reference_runs: the runs whose F ranks the
    random and replay rows (one per seed)."""
    started = time.time()
    layout = truth.info.state_layout
    m_max = max(budgets)
    per = {name: [[] for _ in rs] for name, rs in runs.items()}
    per |= {name: [[] for _ in reference_runs] for name in ("random", "replay")} | {"oracle": [[]]}
    searched = {f"{name}{SEARCH_SUFFIX}": [[] for _ in rs] for name, rs in runs.items()} if search_budgets else {}
    for s, state in enumerate(truth.states):
        rng = np.random.default_rng([seed, s])
        rows = draw_goals(truth, state, outcome_valid, goals, rng)
        goal_list = [Goal(state.next_states[r], tolerance=tolerance) for r in rows]
        per["oracle"][0].append(_oracle(truth, state, goal_list, layout, outcome_valid, budgets, k, separation))
        sources = [(name, i, run, None) for name, rs in runs.items() for i, run in enumerate(rs)]
        uniform = np.random.default_rng([seed, s, 1]).uniform(-1, 1, (m_max, truth.low.size))
        order = np.random.default_rng([seed, s, 2]).permutation(len(replay_actions))
        sources += [("random", i, run, uniform) for i, run in enumerate(reference_runs)]
        sources += [("replay", i, run, replay_actions[order]) for i, run in enumerate(reference_runs)]
        for name, i, run, given in sources:
            if given is None:
                cands = draw_candidates(run, state.state, state.image, m_max, rng=[seed, s, 3])
            else:
                cands = score_actions(run, state.state, state.image, given)
            picks = _picks(layout, truth.task, goal_list, cands, budgets, k, separation, weight, floor)
            ratios, valid = _simulate_picks(truth, state, cands, picks, goal_list, layout, simulate, outcome_valid)
            per[name][i].append(_score(picks, ratios, valid, budgets, len(goal_list)))
            if given is None and search_budgets:
                searched[f"{name}{SEARCH_SUFFIX}"][i].append(_search(
                    truth, state, run, goal_list, layout, simulate, outcome_valid, search_budgets, k, separation,
                    weight, floor, np.random.default_rng([seed, s, 4])))
            if progress:
                progress(1)
    rows = {name: [_mean_over_states(states, budgets) for states in seeds] for name, seeds in per.items()}
    rows |= {name: [_mean_over_states(states, search_budgets) for states in seeds] for name, seeds in searched.items()}
    return {"rows": rows, "budgets": list(budgets), "search_budgets": list(search_budgets), "k": k,
            "goals_per_state": goals, "separation": separation, "weight": weight, "floor": floor,
            "num_states": len(truth.states), "seed": seed,
            "tolerance": Goal(truth.states[0].state, tolerance=tolerance).tolerances(truth.task),
            "runtime_s": round(time.time() - started, 1)}


def _mean_over_states(states: list[dict], budgets) -> dict:
    return {str(m): {key: float(np.mean([st[m][key] for st in states])) for key in states[0][m]} for m in budgets}
