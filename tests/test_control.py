import numpy as np
import pytest

from bloomtrack.control import FrontTrackingLaw, LowPassGradient, WeightedMovingAverage
from bloomtrack.vehicle import KinematicVehicle, wrap_angle


def test_on_the_front_only_follow_acts():
    law = FrontTrackingLaw(alpha_seek=10, alpha_follow=1, delta_ref=7.45)
    out = law.command(7.45, np.array([1.0, 0.0]), speed_m_s=1.0)
    np.testing.assert_allclose(out.seek, [0.0, 0.0])
    np.testing.assert_allclose(out.follow, [0.0, 1.0])  # R(+90 deg) east = north
    np.testing.assert_allclose(out.direction, [0.0, 1.0])
    np.testing.assert_allclose(out.velocity, [0.0, 1.0])


def test_off_the_front_seek_dominates_and_points_the_right_way():
    law = FrontTrackingLaw(alpha_seek=10, alpha_follow=1, delta_ref=7.45)
    below = law.command(5.0, np.array([0.0, 1.0]), speed_m_s=2.0)  # low side: go up the gradient
    assert np.linalg.norm(below.seek) > 10 * np.linalg.norm(below.follow)
    assert below.direction[1] > 0.99 and np.linalg.norm(below.velocity) == pytest.approx(2.0)
    above = law.command(10.0, np.array([0.0, 1.0]), speed_m_s=1.0)  # high side: go down it
    assert above.direction[1] < -0.99


def test_follow_side_flips_the_follow_direction():
    g = np.array([0.6, 0.8])
    plus = FrontTrackingLaw(follow_side=1).components(7.45, g)[1]
    minus = FrontTrackingLaw(follow_side=-1).components(7.45, g)[1]
    np.testing.assert_allclose(plus, [-0.8, 0.6])
    np.testing.assert_allclose(minus, [0.8, -0.6])
    with pytest.raises(ValueError, match="follow_side"):
        FrontTrackingLaw(follow_side=0)


def test_weighted_moving_average():
    f = WeightedMovingAverage((0.2, 0.3, 0.5))
    assert f.update(1.0) == pytest.approx(1.0)
    assert f.update(2.0) == pytest.approx((0.3 * 1 + 0.5 * 2) / 0.8)
    assert f.update(3.0) == pytest.approx(0.2 * 1 + 0.3 * 2 + 0.5 * 3)
    assert f.update(4.0) == pytest.approx(0.2 * 2 + 0.3 * 3 + 0.5 * 4)


def test_low_pass_gradient_is_the_papers_recursive_filter():
    lp = LowPassGradient(alpha=0.97)
    g0 = lp.update([2.0, 0.0])  # the first input, made unit
    np.testing.assert_allclose(g0, [1.0, 0.0])
    g1 = lp.update([0.0, 5.0])  # 0.97 g0 + 0.03 unit(input), not renormalised
    np.testing.assert_allclose(g1, [0.97, 0.03], rtol=1e-12)
    g2 = lp.update([0.0, 0.1])
    np.testing.assert_allclose(g2, [0.97 * 0.97, 0.97 * 0.03 + 0.03], rtol=1e-12)
    np.testing.assert_allclose(lp.update([0.0, 0.0]), g2)  # a zero gradient keeps the last one
    np.testing.assert_allclose(lp.update([np.nan, 1.0]), g2)  # so does a non-finite one
    for _ in range(2000):  # a steady input: g converges to it
        g = lp.update([0.0, 3.0])
    np.testing.assert_allclose(g, [0.0, 1.0], atol=1e-12)


def test_kinematic_vehicle_turn_rate_and_step():
    v = KinematicVehicle((0.0, 0.0), 0.0, speed_m_s=1.0)
    v.step(1.0, np.pi / 2)
    np.testing.assert_allclose(v.xy, [0.0, 1.0], atol=1e-12)  # unlimited: turns at once
    v.step(2.0, np.pi / 2, speed_m_s=0.5)
    np.testing.assert_allclose(v.position, (0.0, 2.0), atol=1e-12)  # a new speed from this step on
    lim = KinematicVehicle((0.0, 0.0), 0.0, speed_m_s=1.0, max_turn_rate_rad_s=np.radians(10))
    lim.step(1.0, np.pi / 2)
    assert lim.heading == pytest.approx(np.radians(10))
    lim.step(1.0, np.pi / 2, current_m_s=(0.5, 0.0))
    assert lim.xy[0] == pytest.approx(np.cos(np.radians(10)) + np.cos(np.radians(20)) + 0.5)
    assert float(wrap_angle(3 * np.pi)) == pytest.approx(np.pi)


def test_nearest_psd_2x2_leaves_a_covariance_alone_and_mends_an_indefinite_one():
    """A positive semi-definite matrix comes back as it is (bit for bit); an indefinite one as numpy's
    eigendecomposition with the negative eigenvalues set to 0."""
    from bloomtrack.gp.online import nearest_psd_2x2

    for m in [(1.0, 0.0, 1.0), (2e-8, 1e-8, 3e-8), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)]:
        assert nearest_psd_2x2(*m) == m
    for m in [(1.0, 2.0, 1.0), (-1.0, 0.0, 2.0), (-2.1e-7, 3.2e-8, -2.8e-7), (0.0, 4.4e-7, 0.0), (1.0, 0.3, -0.5)]:
        w, v = np.linalg.eigh(np.array([[m[0], m[1]], [m[1], m[2]]]))
        ref = v @ np.diag(np.maximum(w, 0.0)) @ v.T
        out = nearest_psd_2x2(*m)
        np.testing.assert_allclose(out, [ref[0, 0], ref[0, 1], ref[1, 1]], atol=1e-15 * max(1.0, abs(w).max()))
        assert out[0] >= 0 and out[2] >= 0 and out[0] * out[2] - out[1] ** 2 >= -1e-12 * max(out) ** 2


def test_the_gradient_kalman_filter_survives_an_indefinite_measurement_covariance():
    """A re-fitted GP in a fleet once gave the Kalman filter a gradient covariance with negative variances
    (rounding in M - W^T W): the filter's own covariance came out indefinite (its variances clipped at 0, the
    covariance kept) and a later estimate, pointing the right way, flipped the filtered gradient by 3 rad for
    the rest of the mission.  Recorded inputs: the filter stays positive semi-definite and with the estimate."""
    from bloomtrack.control import GradientKalman

    kf = GradientKalman(85.0, (1700.0, 2000.0))
    kf._g, kf._P = (5.77e-4, -3.57e-3), (3.35e-8, 2.20e-8, 8.59e-8)
    steps = [((4.21e-4, -3.78e-3), (-2.10e-7, 3.21e-8, -2.77e-7))] + [
        ((4.21e-4, -3.78e-3), (2.99e-8, 2.5e-8, 9.75e-8))
    ] * 5
    for (gx, gy), cov in steps:
        fx, fy = kf.update_xy(gx, gy, cov, 1.0)
        angle = abs(np.arctan2(gx * fy - gy * fx, gx * fx + gy * fy))
        assert angle < 0.2, angle
        p00, p01, p11 = kf._P
        assert p00 >= 0 and p11 >= 0 and p00 * p11 >= p01 * p01
