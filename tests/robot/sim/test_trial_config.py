"""A trial's settings: typed parts, validation, and the shared phantom."""

import math

import pytest

from navigation.sim.freehand import Occlusion
from navigation.sim.jaw_motion import Jerk
from planning.errors import InputError
from robot.sim.trial_config import TrialConfig, trial_phantom
from robot.supervisor import SupervisorLimits


def test_defaults_are_typed():
    cfg = TrialConfig()
    assert cfg.supervisor == SupervisorLimits() and cfg.jerk is None and cfg.occlusions == ()
    cfg = TrialConfig(
        jerk=Jerk(0.5, (0.0, 1e-3, 0.0), duration=0.1),
        occlusions=(Occlusion(1.0, 1.2, "patient"),),
        supervisor=SupervisorLimits(dwell_time=0.05),
    )
    assert cfg.jerk.t0 == 0.5 and cfg.occlusions[0].role == "patient"
    assert cfg.supervisor.dwell_time == 0.05
    assert TrialConfig().characterise_markers is True  # on by default


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"depth_margin": 3e-3}, "depth_margin"),
        ({"max_time": math.nan}, "max_time"),
        ({"characterise_markers": 1}, "characterise_markers"),
    ],
)
def test_bad_settings_are_refused(kw, field):
    with pytest.raises(InputError, match=field):
        TrialConfig(**kw)


def test_the_phantom_is_built_once_and_checked():
    assert trial_phantom(3) is trial_phantom(3)
    with pytest.raises(InputError, match="fiducials"):
        trial_phantom(7)
