"""The harvest state machine's table (pure)."""

import pytest

from app.harvest.states import (
    RETRYABLE,
    TRANSITIONS,
    Outcome,
    State,
    TransitionError,
    check_transition,
)


def test_every_state_has_transitions_and_is_reachable():
    assert set(TRANSITIONS) == set(State)
    seen, frontier = {State.IDLE}, [State.IDLE]
    while frontier:
        for nxt in TRANSITIONS[frontier.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    assert seen | {State.STOPPED, State.FAULT} == set(State)


def test_illegal_transition_refused_and_stop_always_allowed():
    with pytest.raises(TransitionError, match="idle cannot go to grasping"):
        check_transition(State.IDLE, State.GRASPING)
    for s in State:
        check_transition(s, State.STOPPED)
    check_transition(State.STOPPED, State.HOMING)  # the operator can always send it home


def test_retry_only_where_it_helps():
    assert Outcome.MISSED_GRASP in RETRYABLE and Outcome.NO_DETECTION in RETRYABLE
    for never in (Outcome.PICKED, Outcome.REFUSED, Outcome.UNREACHABLE, Outcome.STOPPED):
        assert never not in RETRYABLE
