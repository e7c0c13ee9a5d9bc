"""How strict the procedure's steps are: defaults, the quick windows, refused settings."""

from __future__ import annotations

import math

import pytest

from navigation.procedure.config import ProcedureConfig
from planning.errors import InputError


def test_defaults_and_quick() -> None:
    c = ProcedureConfig()
    assert (c.recognise_consecutive, c.digitize_window, c.pivot_max_attempts) == (5, 48, 3)
    assert c.max_fre == 1.0e-3 and c.pivot_min_spread == pytest.approx(math.radians(20.0))
    q = ProcedureConfig.quick(seed=4)
    assert (q.recognise_consecutive, q.digitize_window, q.seed) == (3, 24, 4)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"pivot_method": "magic"},
            r"ProcedureConfig\.pivot_method: got magic, expected algebraic",
        ),
        ({"digitize_window": 1}, r"ProcedureConfig\.digitize_window: got 1, expected ≥ 2 frames"),
        (
            {"recognise_max_frames": 0},
            r"ProcedureConfig\.recognise_max_frames: got 0, expected ≥ 1",
        ),
        ({"pivot_max_attempts": True}, r"ProcedureConfig\.pivot_max_attempts: got True"),
        ({"max_fre": float("nan")}, r"ProcedureConfig\.max_fre: got nan, expected > 0"),
        ({"pivot_min_spread": -0.1}, r"ProcedureConfig\.pivot_min_spread: got -0.1, expected ≥ 0"),
        ({"ct_fle": 0.01}, r"ProcedureConfig\.ct_fle: got 0\.01, expected 0–0\.005 m"),
        ({"seating_spec": -1e-4}, r"ProcedureConfig\.seating_spec: got -0\.0001"),
    ],
)
def test_bad_settings_are_refused(changes: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        ProcedureConfig(**changes)


def test_former_name_reads_the_same_gates() -> None:
    from navigation.procedure.config import RunnerConfig

    assert RunnerConfig is ProcedureConfig and RunnerConfig().max_fre == 1.0e-3
