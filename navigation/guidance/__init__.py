"""Guidance: the transform chain (eq. 1) and the figures shown to the surgeon.

`chain` (`TransformChain`, `T_path_tip`), `guide` (lateral, depth, remaining, angle, status).
"""
