"""The rest of a frame tracked in part: spots matched between the windows and the full
frame, the found markers' points left out, the result joined."""

import numpy as np

from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.tracking.frame_rest import SAME_SPOT_PX, join, split_points, spot_index
from navigation.tracking.windowed import WindowedFrame
from navigation.vision.blob_config import Blobs
from navigation.vision.stereo import StereoPoints


def _blobs(c):
    c = np.asarray(c, float).reshape(-1, 2)
    n = len(c)
    return Blobs(c, np.full(n, 9), np.full(n, 200, np.uint8), np.ones(n), np.ones(n))


def test_spot_index_finds_the_same_spot_only():
    full = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]])
    spots = np.array([[30.0, 40.0 + 1e-12], [50.0, 60.0], [10.0 + 10 * SAME_SPOT_PX, 20.0]])
    np.testing.assert_array_equal(spot_index(full, spots), [1, 2, -1])
    assert spot_index(full, np.zeros((0, 2))).shape == (0,)
    np.testing.assert_array_equal(spot_index(np.zeros((0, 2)), spots), [-1, -1, -1])


def test_split_and_join():
    """Marker 0 posed in the windows on two points; the full frame has those two (on the
    same spots, in another order) and two more — one sharing a left spot with marker 0's
    LED (another pair: kept).  The rest are the two others; joined, marker 0 keeps its
    windowed pose and points first, marker 1 its new pose on the rest."""
    wl, wr = _blobs([[5, 5], [7, 7]]), _blobs([[1, 5], [3, 7]])
    wp = StereoPoints(np.array([[0, 0, 0.5], [0, 0.01, 0.5]]), np.zeros(2), np.array([0, 1]),
                      np.array([0, 1]))  # fmt: skip
    T = np.eye(4)
    posed = MarkerPose("A", MarkerStatus.OK, T, 0.0, (0, 1), 0.0)
    out = WindowedFrame([posed, MarkerPose.missing("B", 0.0)], [(0, 1), ()], wp, (wl, wr),
                        ([], []))  # fmt: skip
    left = _blobs([[9, 9], [7, 7], [5, 5]])
    right = _blobs([[3, 7], [8, 9], [1, 5]])
    pts = StereoPoints(np.array([[1, 0, 0.5], [0, 0.01, 0.5], [0, 0, 0.5], [2, 0, 0.5]]),
                       np.arange(4.0), np.array([0, 1, 2, 1]), np.array([1, 0, 2, 1]))  # fmt: skip
    split = split_points(left, right, pts, out)
    assert split.found == [0] and split.used == [0, 1]
    np.testing.assert_array_equal(split.spot_left, [2, 1])
    np.testing.assert_array_equal(split.spot_right, [2, 0])
    np.testing.assert_array_equal(split.rest.points, pts.points[[0, 3]])
    np.testing.assert_array_equal(split.rest.left_index, [0, 1])
    new_b = MarkerPose("B", MarkerStatus.OK, T, 0.0, (0, 1), 0.0)
    poses, index, points = join(["A", "B"], out, split, {"A": out.poses[1], "B": new_b},
                                {"A": (), "B": (1, 0)})  # fmt: skip
    assert poses["A"] is posed and poses["B"] is new_b
    assert index == {"A": (0, 1), "B": (3, 2)}
    np.testing.assert_array_equal(points.points[[0, 1]], wp.points)
    np.testing.assert_array_equal(points.points[[3, 2]], pts.points[[3, 0]])
    np.testing.assert_array_equal(points.left_index, [2, 1, 0, 1])
    np.testing.assert_array_equal(points.right_index, [2, 0, 1, 1])
    poses, index, _ = join(["A", "B"], out, split, {}, {})
    assert not poses["B"].has_pose and index["B"] == ()
