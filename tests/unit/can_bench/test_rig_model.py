"""The rig model: the physics the emulator plays (thesis 7.1, table 7.4)."""
from __future__ import annotations

import math

import pytest

from ruvifist_hil.bench.rig_model import BETA_PULLEY, G, RigModel


def test_joint_stays_closed_until_rope_force_exceeds_preload_plus_friction():
    rig = RigModel(BETA_PULLEY, preload_n=10 * G)
    threshold_n = 10 * G + BETA_PULLEY.friction_reserve_n
    rig.apply(0.99 * threshold_n * BETA_PULLEY.bc_m / BETA_PULLEY.bd_m)
    assert rig.opening_rad == pytest.approx(BETA_PULLEY.rest_opening_rad)
    rig.apply(1.5 * threshold_n * BETA_PULLEY.bc_m / BETA_PULLEY.bd_m)
    assert rig.opening_rad > BETA_PULLEY.rest_opening_rad


def test_unloading_stays_more_open_than_loading_at_the_same_force():
    rig = RigModel(BETA_PULLEY, preload_n=6 * G)
    rig.apply(18 * G)
    loading = rig.opening_rad
    rig.apply(28 * G)
    rig.apply(18 * G)
    assert rig.opening_rad > loading + math.radians(0.5)


def test_preload_is_lost_only_while_the_rope_slides():
    rig = RigModel(BETA_PULLEY, preload_n=14.2 * G)
    rig.apply(3 * G)
    assert rig.preload_n == pytest.approx(14.2 * G)       # held by friction: no sliding
    rig.apply(27.5 * G)
    rig.apply(0.0)
    assert 0.5 * 14.2 * G < rig.preload_n < 14.2 * G
    rig.retension(14.2 * G)
    assert rig.rope_tension_n == pytest.approx(14.2 * G)


def test_negative_preload_is_refused():
    with pytest.raises(ValueError, match="preload must be >= 0 N"):
        RigModel(BETA_PULLEY, preload_n=-1.0)
