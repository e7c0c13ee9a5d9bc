"""Shared fixtures.  Tests are seeded; nothing here reads the network or a display."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
