"""Compiled equations of motion, RK4 and autopilots of AUV3DOF (numba); the model is described in auv3dof.py.

A mission step is 20 RK4 substeps of four evaluations each, 3.4 million evaluations in a 42 000-step
mission: in Python floats that was 1 ms a step.  Parameters travel as one float array P (indices
below, filled by auv3dof.pack_params); the state as s = [x, y, psi, u, v, r].
"""

from __future__ import annotations

import math

from numba import njit

RHO = 1026.0  # sea water density (kg m-3)

(
    M11,
    M22,
    M66,
    M_A11,
    M_A22,
    DRAG_K,
    T_SURGE,
    T_SWAY,
    T_YAW,
    THRUST_VECTOR,
    RUDDER_Q,
    DELTA_MAX,
    PROP_D,
    THRUST_DEDUCTION,
    WAKE,
    KT0,
    KT_MAX,
    J_MAX,
    RPM_MAX,
    HEADING_KP,
    HEADING_KI,
    HEADING_KD,
    SPEED_KP,
    SPEED_KI,
    HALF_LENGTH,
    CROSSFLOW_K,
    N_PARAMS,
) = range(27)
# controller state: heading-error integral, speed-error integral, rpm, rudder/thrust angle
E_INT, SPEED_INT, RPM, DELTA = range(4)


@njit(cache=True)
def thrust(P, rpm, U):
    """Propeller thrust (N) after thrust deduction; KT linear in the advance number J."""
    n = rpm / 60.0
    D = P[PROP_D]
    if n > 0:
        Va = P[WAKE] * U
        X = RHO * D**4 * (P[KT0] * n * abs(n) + (P[KT_MAX] - P[KT0]) / P[J_MAX] * (Va / D) * abs(n))
    else:
        X = RHO * D**4 * P[KT0] * n * abs(n)
    return (1.0 - P[THRUST_DEDUCTION]) * X


@njit(cache=True)
def crossflow(P, vr, r):
    """Cross-flow drag (sway force, yaw moment) by strip theory, integrated in closed form.

    Y = -1/2 rho Cd D int w|w| dx,  N = -1/2 rho Cd D int x w|w| dx,  w(x) = v_r + x r, x in [-a, a].
    With F(w) = w^2|w|/3 and G(w) = w^3|w|/4: int w|w| dx = [F]/r, int x w|w| dx = [G - v_r F]/r^2.
    """
    a = P[HALF_LENGTH]
    k = P[CROSSFLOW_K]
    if abs(r) * a < 1e-6 * max(abs(vr), 1e-9):  # r ~ 0: w is constant along the hull
        return k * vr * abs(vr) * 2 * a, k * r * (abs(vr) * 4 * a**3 / 3)
    w1 = vr + a * r
    w0 = vr - a * r
    F1 = w1 * w1 * abs(w1) / 3
    F0 = w0 * w0 * abs(w0) / 3
    G1 = w1**3 * abs(w1) / 4
    G0 = w0**3 * abs(w0) / 4
    return k * (F1 - F0) / r, k * ((G1 - G0) - vr * (F1 - F0)) / (r * r)


@njit(cache=True)
def derivatives(P, psi, u, v, r, delta, rpm, cx, cy):
    """(x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot) for actuator angle delta (+ turns left) and rpm."""
    c = math.cos(psi)
    s = math.sin(psi)
    # current in the body frame; its body-frame derivative (irrotational, constant in earth frame)
    uc = c * cx + s * cy
    vc = -s * cx + c * cy
    ur = u - uc
    vr = v - vc
    Ur2 = ur * ur + vr * vr
    Ur = math.sqrt(Ur2)
    U = math.hypot(u, v)
    m11, m22, m66 = P[M11], P[M22], P[M66]
    # C_RB + C_A (3-DOF, diagonal mass matrices); the yaw Munk moment is omitted (auv3dof docstring)
    cor_x = -P[M_A22] * vr * r
    cor_y = P[M_A11] * ur * r
    fade = math.exp(-3.0 * Ur)
    X = P[DRAG_K] * ur * abs(ur) - m11 / P[T_SURGE] * ur * fade - cor_x
    Y_cf, N_cf = crossflow(P, vr, r)
    Y = Y_cf - m22 / P[T_SWAY] * vr * fade - cor_y
    N = N_cf - m66 / P[T_YAW] * r * fade
    T = thrust(P, rpm, U)
    a = P[HALF_LENGTH]
    if P[THRUST_VECTOR] == 0.0:  # tail rudder
        q = P[RUDDER_Q] * Ur2
        lift = -q * delta  # at the stern, x = -a: + delta turns the bow left
        X += T - q * delta * delta
        Y += lift
        N += -a * lift
    else:  # thrust vector at the stern: + delta pushes the stern right, turning the bow left
        Y_act = -T * math.sin(delta)
        X += T * math.cos(delta)
        Y += Y_act
        N += -a * Y_act
    # M is diagonal here (x_g = 0), so M^-1 tau is a division; plus the current's body-frame rate
    return c * u - s * v, s * u + c * v, r, X / m11 + r * vc, Y / m22 - r * uc, N / m66


@njit(cache=True)
def rk4(P, s, h, delta, rpm, cx, cy):
    """One classical Runge-Kutta step of s = [x, y, psi, u, v, r], in place."""
    k1 = derivatives(P, s[2], s[3], s[4], s[5], delta, rpm, cx, cy)
    k2 = derivatives(
        P,
        s[2] + 0.5 * h * k1[2],
        s[3] + 0.5 * h * k1[3],
        s[4] + 0.5 * h * k1[4],
        s[5] + 0.5 * h * k1[5],
        delta,
        rpm,
        cx,
        cy,
    )
    k3 = derivatives(
        P,
        s[2] + 0.5 * h * k2[2],
        s[3] + 0.5 * h * k2[3],
        s[4] + 0.5 * h * k2[4],
        s[5] + 0.5 * h * k2[5],
        delta,
        rpm,
        cx,
        cy,
    )
    k4 = derivatives(P, s[2] + h * k3[2], s[3] + h * k3[3], s[4] + h * k3[4], s[5] + h * k3[5], delta, rpm, cx, cy)
    for i in range(6):
        s[i] = s[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@njit(cache=True)
def open_loop(P, s, n, h, delta, rpm, cx, cy, track):
    """n substeps with fixed actuators; track[k] = (x, y) after substep k."""
    for k in range(n):
        rk4(P, s, h, delta, rpm, cx, cy)
        track[k, 0] = s[0]
        track[k, 1] = s[1]


@njit(cache=True)
def guided(P, s, ctl, carrot_x, carrot_y, cx, cy, n, h, speed_setpoint, rpm_ff):
    """n substeps towards a carrot: line of sight, heading PID on delta, speed PI on rpm, then RK4."""
    two_pi = 2.0 * math.pi
    for _ in range(n):
        los = math.atan2(carrot_y - s[1], carrot_x - s[0])  # line of sight
        e = math.pi - (math.pi - (los - s[2])) % two_pi  # wrapped to (-pi, pi]
        ctl[E_INT] = min(max(ctl[E_INT] + e * h, -1.0), 1.0)
        delta = P[HEADING_KP] * e + P[HEADING_KI] * ctl[E_INT] - P[HEADING_KD] * s[5]
        if abs(delta) > P[DELTA_MAX]:
            delta = math.copysign(P[DELTA_MAX], delta)
            ctl[E_INT] -= e * h  # anti-windup: hold the integral while saturated
        ev = speed_setpoint - s[3]
        ctl[SPEED_INT] = min(max(ctl[SPEED_INT] + ev * h, -5.0), 5.0)
        rpm = min(max(rpm_ff + P[SPEED_KP] * ev + P[SPEED_KI] * ctl[SPEED_INT], 0.0), P[RPM_MAX])
        ctl[RPM] = rpm
        ctl[DELTA] = delta
        rk4(P, s, h, delta, rpm, cx, cy)
