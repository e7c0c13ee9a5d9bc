"""Orientation letters and words (navigation.display.orientation): known answers in LPS."""

import numpy as np
import pytest

from navigation.display.orientation import EdgeLetters, letter, offset_words
from navigation.display.projection import FRONT, LATERAL_LEFT, LATERAL_RIGHT, TOP
from planning.errors import InputError

MM = 1e-3


@pytest.mark.parametrize(
    ("d", "expected"),
    [((1, 0, 0), "L"), ((-1, 0, 0), "R"), ((0, 1, 0), "P"), ((0, -1, 0), "A"),
     ((0, 0, 1), "S"), ((0, 0, -1), "I"), ((0.2, -0.9, 0.3), "A")],
)  # fmt: skip
def test_letter_of_lps_directions(d, expected):
    assert letter(d) == expected


@pytest.mark.parametrize(
    ("spec", "edges"),
    [
        (TOP, ("L", "R", "P", "A")),  # seen from above, posterior up
        (FRONT, ("L", "R", "S", "I")),  # radiological: patient left on the screen's right
        (LATERAL_LEFT, ("P", "A", "S", "I")),
        (LATERAL_RIGHT, ("A", "P", "S", "I")),
    ],
)
def test_edge_letters_of_the_views(spec, edges):
    e = EdgeLetters.of(spec.right, spec.up)
    assert (e.right, e.left, e.top, e.bottom) == edges


def test_axis_names_run_from_left_to_right_edge():
    e = EdgeLetters.of(TOP.right, TOP.up)
    assert e.x_axis == "patient right ← mm → patient left"
    assert e.y_axis == "anterior ← mm → posterior"


def test_offset_words_have_no_sign_to_disagree_with_depth():
    # 10.07 mm below the entry along +z (superior) normal: inferior, never "-10.1"
    assert offset_words(-10.07 * MM, (0, 0, 1)) == "10.1 mm I"
    assert offset_words(2.26 * MM, (0, 0, 1)) == "2.3 mm S"
    assert offset_words(0.3 * MM, (-1, 0, 0)) == "0.3 mm R"
    assert offset_words(0.01 * MM, (0, 0, 1)) == "0.0 mm"


def test_bad_directions_raise():
    with pytest.raises(InputError, match="direction"):
        letter((0, 0, 0))
    with pytest.raises(InputError, match="direction"):
        letter((np.nan, 0, 1))
    with pytest.raises(InputError, match="offset"):
        offset_words(np.inf, (0, 0, 1))
