"""Action proposals for a goal from a trained run (propose.py) and what a goal is (goals.py)."""
from ndiv_train.plan.goals import TOLERANCES, Goal, goal_distance
from ndiv_train.plan.propose import (Candidates, Proposals, draw_candidates, interpolate, pick, propose, score_actions,
                                     search_candidates)

__all__ = ["TOLERANCES", "Candidates", "Goal", "Proposals", "draw_candidates", "goal_distance", "interpolate",
           "pick", "propose", "score_actions", "search_candidates"]
