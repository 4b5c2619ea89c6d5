"""The hold rule, pinned on crafted success sequences: held for MORE than hold_steps steps."""

import numpy as np
import pytest

from shadowhand_env.goals import BLOCK_ROTATION
from teleop.hold import hold_stats, keep, successes_from_goals


def seq(*runs: tuple[int, bool]) -> np.ndarray:
    """Build a sequence from (length, value) runs."""
    return np.concatenate([np.full(n, v, dtype=bool) for n, v in runs])


def test_exactly_five_consecutive_is_rejected_six_is_kept():
    five = seq((10, False), (5, True), (85, False))
    six = seq((10, False), (6, True), (84, False))
    assert hold_stats(five).max_hold_steps == 5
    assert not keep(five, hold_steps=5)
    assert keep(six, hold_steps=5)


def test_never_reached():
    s = hold_stats(np.zeros(100, dtype=bool))
    assert (s.success_steps, s.max_hold_steps, s.first_success_step, s.hold_start_step) == (0, 0, None, None)
    assert s.reason() == "goal never reached"
    assert not keep(np.zeros(100, dtype=bool))


def test_hold_that_starts_late_and_runs_to_the_end():
    s = seq((94, False), (6, True))
    st = hold_stats(s)
    assert (st.first_success_step, st.hold_start_step, st.max_hold_steps) == (94, 94, 6)
    assert keep(s)
    assert not keep(seq((95, False), (5, True)))


def test_two_separate_holds_neither_long_enough():
    s = seq((3, False), (4, True), (10, False), (5, True), (78, False))
    st = hold_stats(s)
    assert st.success_steps == 9  # success steps add up across holds ...
    assert st.max_hold_steps == 5  # ... but the hold is the longest run, not the sum
    assert st.first_success_step == 3
    assert st.hold_start_step == 17
    assert not keep(s)
    assert st.reason() == "goal held 5 steps, need more than 5"


def test_second_hold_is_the_long_one():
    s = seq((2, True), (1, False), (7, True), (90, False))
    st = hold_stats(s)
    assert (st.first_success_step, st.hold_start_step, st.max_hold_steps, st.success_steps) == (0, 3, 7, 9)
    assert keep(s)
    assert st.reason() is None


def test_hold_steps_threshold_is_a_parameter():
    s = seq((3, True), (97, False))
    assert keep(s, hold_steps=2)
    assert not keep(s, hold_steps=3)
    assert keep(seq((1, True)), hold_steps=0)
    with pytest.raises(ValueError):
        keep(s, hold_steps=-1)


def test_empty_sequence():
    st = hold_stats([])
    assert st.length == 0 and not st.kept()


def test_successes_from_goals_uses_the_shared_goal_function():
    ag = np.zeros((4, 7))
    ag[:, 3] = 1.0  # identity quaternion
    g = ag.copy()
    angle = np.array([0.0, 0.05, 0.2, 0.0])  # rotation about z by these angles
    ag[:, 3] = np.cos(angle / 2)
    ag[:, 6] = np.sin(angle / 2)
    s = successes_from_goals(ag, g)
    assert s.tolist() == BLOCK_ROTATION.success(ag, g).tolist() == [True, True, False, True]
