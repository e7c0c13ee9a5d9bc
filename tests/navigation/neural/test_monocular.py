"""Monocular fallback: the status it reports (its estimates are tested with the trained
network in ``test_recognizer.py`` and ``test_identify.py``; the PnP in ``test_pnp.py``)."""

from navigation.markers.pose import MarkerStatus
from navigation.neural.monocular import MonocularConfig, solve_pnp
from navigation.neural.pnp import MonocularConfig as PnPConfig
from navigation.neural.pnp import solve_pnp as pnp_solve


def test_status_is_monocular():
    assert MarkerStatus.MONOCULAR.has_pose


def test_pnp_names_importable_from_monocular():
    assert MonocularConfig is PnPConfig and solve_pnp is pnp_solve
