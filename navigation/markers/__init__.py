"""Markers: the LED patterns, their distinguishability, identification and pose by SVD.

`geometry` (T, L, Seven, custom JSON), `design` + `congruence` + `design_report` (the design
checker), `pose` (`MarkerPose`, the result of every pose source), `rigid` and `batch_fit`
(SVD fits), `identify/` (geometric identification).
"""
