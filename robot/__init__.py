"""Robot mode: Pinocchio arm model, QP task controller (OSQP), hand-eye registration, safety
supervisor and the PyBullet world.  Imports from ``planning`` and ``navigation``."""
