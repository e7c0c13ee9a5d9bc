"""robot.escape: which retract leaves at the fast escape profile (bone moving under the bur)."""

import pytest

from robot.escape import ESCAPE, JERK_CAUSES, escapes
from robot.supervisor import Cause, Reason


def test_a_force_fault_always_escapes_and_nothing_without_a_reason():
    assert escapes(Reason(Cause.FORCE), jerking=False)
    assert escapes(Reason(Cause.FORCE), jerking=True)
    assert not escapes(None, jerking=True)


@pytest.mark.parametrize("cause", sorted(JERK_CAUSES, key=lambda c: c.value))
def test_a_deviation_escapes_only_while_the_patient_is_seen_jerking(cause):
    assert escapes(Reason(cause, 6e-4), jerking=True)
    assert not escapes(Reason(cause, 6e-4), jerking=False)  # a slow drift: the slow retract


def test_the_ordinary_end_and_lost_tracking_never_escape():
    for cause in (Cause.DWELL_COMPLETE, Cause.TRACKING_LOST, Cause.OPERATOR_ABORT):
        assert not escapes(Reason(cause), jerking=True)


def test_the_escape_outruns_a_jerk_within_its_stated_limits():
    assert ESCAPE.retract_rate == pytest.approx(0.1) and ESCAPE.retract_rate > 0.08
    # its acceleration within 5 ms: 1.5 mm of bone left in ~27 ms from rest
    assert ESCAPE.retract_acceleration / ESCAPE.retract_jerk == pytest.approx(5e-3)
