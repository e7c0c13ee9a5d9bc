"""URDF files shipped with dentnav (arm, handpiece, jaw phantom)."""

from pathlib import Path

#: Directory holding the ``.urdf`` files.
URDF_DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Absolute path of the shipped URDF ``name`` (e.g. ``"arm.urdf"``)."""
    return URDF_DIR / name
