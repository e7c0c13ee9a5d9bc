"""The tracked-frame seam: what a usable pose is (robot.pose_feed)."""

from __future__ import annotations

import numpy as np

from navigation.markers.pose import MarkerPose, MarkerStatus
from robot import tracked_axis
from robot.pose_feed import USABLE, PoseFeed, TrackedFrame, usable


def test_a_usable_pose_has_a_usable_status_and_a_pose():
    ok = MarkerPose("T", MarkerStatus.OK, np.eye(4))
    assert usable(ok) and usable(MarkerPose("T", MarkerStatus.PARTIAL, np.eye(4)))
    assert not usable(None) and not usable(MarkerPose.missing("T"))
    assert not usable(MarkerPose("T", MarkerStatus.OK, None))
    assert MarkerStatus.OK in USABLE


def test_the_tracked_axis_still_exports_the_seam():
    assert tracked_axis.PoseFeed is PoseFeed and tracked_axis.TrackedFrame is TrackedFrame
    assert tracked_axis.USABLE is USABLE
