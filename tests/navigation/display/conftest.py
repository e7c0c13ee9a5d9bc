"""Shared fixtures of the display tests: the phantom, one dashboard per module, pixel finders."""

import numpy as np
import pytest

from navigation.display.render import Dashboard
from navigation.display.scene import DisplayState
from planning import se3
from planning.phantom import PhantomSpec, make_phantom

MM = 1e-3


@pytest.fixture(scope="session")
def phantom():
    return make_phantom(PhantomSpec(seed=3))


@pytest.fixture(scope="module")
def dash():
    return Dashboard()


def tip_in_ct(phantom, x, y, z, tilt=0.0, azimuth=0.0):
    """Tip pose in ct for the tip at (x, y, z) [m] in the path frame, drill axis tilted
    by ``tilt`` toward ``azimuth`` [rad]."""
    axis = [
        np.sin(tilt) * np.cos(azimuth),
        np.sin(tilt) * np.sin(azimuth),
        np.cos(tilt),
    ]
    return phantom.plan.implant().T_ct_path @ se3.frame_from_z(axis, [x, y, z])


def state(phantom, T_ct_tip=None, **kw):
    kw.setdefault("volume", phantom.volume)
    return DisplayState(phantom.plan, T_ct_tip=T_ct_tip, **kw)


def find_colour(rgba, rgb, box=None, tol=12):
    """(centroid (col, row) in continuous pixel coordinates, pixel count) of the pixels
    within ``tol`` of ``rgb`` inside ``box`` = (col0, row0, col1, row1)."""
    c0, r0, c1, r1 = box if box is not None else (0, 0, rgba.shape[1], rgba.shape[0])
    sub = rgba[r0:r1, c0:c1, :3].astype(int)
    mask = np.all(np.abs(sub - np.asarray(rgb)) <= tol, axis=-1)
    n = int(mask.sum())
    if n == 0:
        return None, 0
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean() + c0 + 0.5, rows.mean() + r0 + 0.5]), n
