import math

import numpy as np
import pytest

from bloomtrack.vehicle.auv3dof import (
    AUV3DOF,
    REMUS100,
    SAM_LIKE,
    SAM_TURN_RADIUS_M,
    calibrate_crossflow,
    steady_speed,
    steady_turn_radius,
)


@pytest.mark.parametrize("rpm, speed", [(1525, 2.55), (1000, 1.67)])
def test_remus_steady_surge_speed_within_5_percent(rpm, speed):
    assert steady_speed(REMUS100, rpm) == pytest.approx(speed, rel=0.05)


@pytest.mark.parametrize("rpm, radius", [(1525, 18.5), (599, 23.9)])
def test_remus_turning_radius_with_15_deg_rudder_within_15_percent(rpm, radius):
    r, _ = steady_turn_radius(REMUS100, rpm, math.radians(15))
    assert r == pytest.approx(radius, rel=0.15)


def test_sam_minimum_turn_radius_is_the_named_value():
    auv = AUV3DOF(SAM_LIKE, (0.0, 0.0), 0.0, 1.0)
    r, _ = steady_turn_radius(SAM_LIKE, auv.rpm_for_speed(1.0), SAM_LIKE.delta_max_rad)
    assert r == pytest.approx(SAM_TURN_RADIUS_M, rel=0.02)
    assert calibrate_crossflow(SAM_LIKE, SAM_TURN_RADIUS_M).crossflow_cd == pytest.approx(
        SAM_LIKE.crossflow_cd, rel=0.01
    )
    assert SAM_LIKE.delta_max_rad == pytest.approx(math.radians(7)) and SAM_LIKE.mass_kg == 17.0


def test_positive_rudder_turns_left_and_current_drifts_the_vehicle():
    auv = AUV3DOF(REMUS100, (0.0, 0.0), 0.0, speed_m_s=1.5)
    track = auv.run_open_loop(20.0, math.radians(10), auv.rpm_for_speed(1.5))
    assert track[-1, 1] > 5.0 and auv.heading > 0.3  # counter-clockwise from east
    drift = AUV3DOF(REMUS100, (0.0, 0.0), 0.0, speed_m_s=0.0)
    drift.nu[:] = 0.0
    drift.run_open_loop(100.0, 0.0, 0.0, current=(0.0, 0.3))
    assert drift.xy[1] > 10.0  # carried north by the current


def test_guidance_holds_course_and_speed():
    auv = AUV3DOF(SAM_LIKE, (0.0, 0.0), 0.0, speed_m_s=1.0)
    for _ in range(120):
        auv.step(1.0, math.radians(60))
    assert auv.heading == pytest.approx(math.radians(60), abs=0.02)
    assert auv.speed == pytest.approx(1.0, rel=0.03)
    # against a cross current the line-of-sight carrot keeps the track on course
    auv = AUV3DOF(SAM_LIKE, (0.0, 0.0), 0.0, speed_m_s=1.0)
    start = auv.xy
    for _ in range(200):
        auv.step(1.0, 0.0, current_m_s=(0.0, 0.2))
    d = auv.xy - start
    assert d[0] > 100 and abs(np.degrees(np.arctan2(d[1], d[0]))) < 25
