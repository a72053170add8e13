"""core.evaluation.failure_mode: each of the paper's failure modes (and ours) from the simulator's
milestones, in the order the episode would have met them; a real robot's episode, without
milestones, is unjudged rather than guessed."""

import pytest

from core.evaluation import FAILURE_MODES, LATE, NEAR_M, failure_mode

PUSH = {"reached": True, "reached_at_step": 20, "closest_gap_m": 0.01, "start_to_target_m": 0.15}
OVER = "over the object, never down to it"
STACK = {
    "grasped": True,
    "grasped_at_step": 40,
    "closest_gap_m": 0.01,
    "clearance_m": 0.02,
    "to_base_m": 0.01,
    "base_radius_m": 0.04,
}


@pytest.mark.parametrize(
    "change,mode",
    [
        ({"reached": False, "closest_gap_m": NEAR_M + 0.01}, "never near the object"),
        ({"reached": False, "closest_gap_m": None}, "never near the object"),
        ({"reached": False, "closest_gap_m": NEAR_M - 0.01}, "passed beside the object"),
        ({"to_target_m": 0.2}, "pushed it away from the target"),
        ({"to_target_m": 0.08}, "pushed it short of the target or off line"),
    ],
)
def test_push_failures(change, mode):
    assert failure_mode("push", False, {**PUSH, "to_target_m": 0.1, **change}, 150) == mode
    assert mode in FAILURE_MODES["push"]


@pytest.mark.parametrize(
    "change,mode",
    [
        ({"grasped": False, "closest_gap_m": 0.2}, "never near the object"),
        ({"grasped": False, "closest_gap_m": 0.02}, "fingers did not hold it"),  # an older record
        ({"grasped": False, "closest_gap_m": 0.02, "closest_low_gap_m": 0.03}, "fingers did not hold it"),
        # over it (across the table), but never down at its height there, nor anywhere
        ({"grasped": False, "closest_gap_m": 0.02, "closest_low_gap_m": NEAR_M + 0.01}, OVER),
        ({"grasped": False, "closest_gap_m": 0.02, "closest_low_gap_m": None}, OVER),
        ({"grasped_at_step": int(LATE * 250) + 1}, "grasped too late"),
        ({"clearance_m": -0.01}, "not lifted high enough"),
        ({"to_base_m": 0.06}, "put down beside the large object"),
        ({}, "on the large object, not stacked"),
    ],
)
def test_stack_failures(change, mode):
    assert failure_mode("stack", False, {**STACK, **change}, 250) == mode
    assert mode in FAILURE_MODES["stack"]


def test_success_and_unjudged():
    assert failure_mode("push", True, {**PUSH, "reached": False}, 150) == "success"
    assert failure_mode("stack", True, None, 250) == "success"  # an operator's mark on a real robot
    assert failure_mode("stack", False, None, 250) == "unjudged"  # a real robot: no privileged state
    assert failure_mode("push", None, PUSH, 150) == "unjudged"  # not judged yet
    assert failure_mode("push", False, {"object_lifted_m": 0.0}, 150) == "unjudged"  # another task's milestones
    assert failure_mode("push", False, {"reached": True}, 150) == "unjudged"  # an older record: the milestone only
