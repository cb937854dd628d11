"""A surge-sway-yaw manoeuvring model of a torpedo AUV in Fossen's form, with guidance and autopilots.

    (M_RB + M_A) nu_r_dot + C_RB(nu_r) nu_r + C_A(nu_r) nu_r + D(nu_r) nu_r = tau      (Fossen 2021, eq. 6.x)

State: eta = (x east, y north, psi) with psi counter-clockwise from east, nu = (u, v, r) in a
forward-left-up body frame (r counter-clockwise).  The ocean current enters through the relative
velocity nu_r = nu - nu_c (an irrotational current, constant in the earth frame).
- M_RB: spheroid mass and yaw inertia; M_A: Lamb's k-factors of the prolate spheroid (Fossen 8.4.2).
- C_RB, C_A: the 3-DOF Coriolis/centripetal matrices of the diagonal mass matrices; the yaw
  Munk moment of C_A is left out, as in Fossen's REMUS 100 model (only linear hull lift is modelled).
- D: low-speed linear damping (time constants, fading as exp(-3 U_r)), quadratic axial drag
  1/2 rho S CD_0 u_r |u_r| and cross-flow drag by strip theory in sway and yaw.
- tau: propeller thrust from a Wageningen-B fit linear in the advance number (REMUS 100), or a
  thrust-vectored propeller (SAM-like); a tail rudder's lift 1/2 rho U^2 A CL delta.
Integrated with RK4 at `substep_hz` inside each mission step.  Guidance as on the vehicle: the
law's direction becomes a carrot waypoint `carrot_m` ahead, followed by line-of-sight steering, a
heading PID on the rudder (or thrust angle) and a speed PI on the propeller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .kinematic import wrap_angle

RHO = 1026.0   # sea water density (kg m-3)


@dataclass(frozen=True)
class AUVParams:
    """Hull, actuator and autopilot parameters (SI units)."""

    name: str
    length_m: float
    diameter_m: float
    mass_kg: float | None = None          # None: the neutrally buoyant spheroid's mass
    drag_coefficient: float = 0.42        # axial Cd on the frontal area (Allen et al. 2000)
    crossflow_cd: float = 1.0             # 2-D cross-flow drag coefficient of the hull section
    T_surge_s: float = 20.0               # low-speed linear damping time constants
    T_sway_s: float = 20.0
    T_yaw_s: float = 5.0
    actuator: str = "rudder"              # "rudder" (tail rudder) | "thrust_vector"
    rudder_area_m2: float = 0.10 * 0.05
    rudder_cl: float = 0.5                # rudder lift coefficient per rad
    delta_max_rad: float = math.radians(30.0)
    propeller_diameter_m: float = 0.14
    thrust_deduction: float = 0.1
    wake_factor: float = 0.944            # Va = wake_factor * U
    kt0: float = 0.4566                   # KT at J = 0 and at J = j_max (Wageningen B3-0.718 fit)
    kt_max: float = 0.1798
    j_max: float = 0.6632
    rpm_max: float = 1525.0
    # autopilot
    heading_kp: float = 2.0
    heading_ki: float = 0.05
    heading_kd: float = 4.0
    speed_kp: float = 400.0               # rpm per (m/s) of error
    speed_ki: float = 40.0
    carrot_m: float = 10.0                # carrot distance ahead for the law's direction

    @property
    def a(self) -> float:
        return self.length_m / 2

    @property
    def b(self) -> float:
        return self.diameter_m / 2


# REMUS 100 (Fossen 2021, section 8.4.2).  crossflow_cd is set so the 15 deg turning circle sits at
# the geometric mean of the 6-DOF reference model's radii (18.5 m at 1525 rpm, 23.9 m at 599 rpm): this
# 3-DOF model's radius hardly changes with speed, so it lands 13 % above the one and 12 % below the other.
REMUS100 = AUVParams(name="REMUS 100", length_m=1.6, diameter_m=0.19, crossflow_cd=0.62)
# SAM (KTH/SMaRC): 1.5 m, about 17 kg, thrust vectoring +-7 deg.  Its minimum turning radius at 1 m/s,
# about 5 m, is what `calibrate_crossflow` tunes crossflow_cd to reach (SAM_TURN_RADIUS_M below).
SAM_TURN_RADIUS_M = 5.0
SAM_LIKE = AUVParams(name="SAM-like", length_m=1.5, diameter_m=0.152, mass_kg=17.0, actuator="thrust_vector",
                     delta_max_rad=math.radians(7.0), propeller_diameter_m=0.1, rpm_max=2000.0,
                     crossflow_cd=0.1383, carrot_m=5.0, heading_kp=1.5, heading_kd=2.0)
# crossflow_cd = calibrate_crossflow(SAM_LIKE, SAM_TURN_RADIUS_M).crossflow_cd (checked in the tests)
MODELS = {"remus100": REMUS100, "sam": SAM_LIKE}


class AUV3DOF:
    """The manoeuvring model plus its autopilots; `step(dt, course, current)` like KinematicVehicle."""

    def __init__(self, params: AUVParams, xy, heading_rad: float, speed_m_s: float = 1.0,
                 substep_hz: float = 20.0) -> None:
        if substep_hz < 10:
            raise ValueError(f"substep_hz must be >= 10; got {substep_hz}")
        self.p = params
        self.speed_setpoint = float(speed_m_s)
        self.substep_hz = float(substep_hz)
        a, b = params.a, params.b
        spheroid = 4.0 / 3.0 * math.pi * RHO * a * b * b
        m = params.mass_kg if params.mass_kg is not None else spheroid
        Iz = m / 5.0 * (a * a + b * b)
        e = math.sqrt(1.0 - (b / a) ** 2)
        log_term = math.log((1 + e) / (1 - e))
        alpha0 = 2 * (1 - e * e) / e ** 3 * (0.5 * log_term - e)
        beta0 = 1 / e ** 2 - (1 - e * e) / (2 * e ** 3) * log_term
        k1, k2 = alpha0 / (2 - alpha0), beta0 / (2 - beta0)
        k_prime = e ** 4 * (beta0 - alpha0) / ((2 - e * e) * (2 * e * e - (2 - e * e) * (beta0 - alpha0)))
        self.m, self.Iz = m, Iz
        self.M_RB = np.diag([m, m, Iz])
        self.M_A = np.diag([spheroid * k1, spheroid * k2, k_prime * (spheroid / 5.0 * (a * a + b * b))])
        self.M = self.M_RB + self.M_A
        self._mdiag = (float(self.M[0, 0]), float(self.M[1, 1]), float(self.M[2, 2]))
        self._m_a11 = float(m + self.M_A[0, 0])     # m + A11, m + A22 for the Coriolis terms
        self._m_a22 = float(m + self.M_A[1, 1])
        S = 0.7 * params.length_m * params.diameter_m
        self.S = S
        self.CD0 = params.drag_coefficient * math.pi * b * b / S
        self.eta = np.array([*np.asarray(xy, dtype=float).reshape(2), float(heading_rad)])
        self.nu = np.array([speed_m_s, 0.0, 0.0])
        self.delta = 0.0
        self.rpm = self.rpm_for_speed(speed_m_s)
        self._e_int = 0.0
        self._speed_int = 0.0

    # ------------------------------------------------------------------ equations of motion
    def thrust(self, rpm: float, U: float) -> float:
        """Propeller thrust (N) after thrust deduction; KT linear in the advance number J."""
        p = self.p
        n = rpm / 60.0
        D = p.propeller_diameter_m
        if n > 0:
            Va = p.wake_factor * U
            X = RHO * D ** 4 * (p.kt0 * n * abs(n) + (p.kt_max - p.kt0) / p.j_max * (Va / D) * abs(n))
        else:
            X = RHO * D ** 4 * p.kt0 * n * abs(n)
        return (1.0 - p.thrust_deduction) * X

    def _crossflow(self, vr: float, r: float) -> tuple[float, float]:
        """Cross-flow drag (sway force, yaw moment) by strip theory, integrated in closed form.

        Y = -1/2 rho Cd D int w|w| dx,  N = -1/2 rho Cd D int x w|w| dx,  w(x) = v_r + x r, x in [-a, a].
        With F(w) = w^2|w|/3 and G(w) = w^3|w|/4: int w|w| dx = [F]/r, int x w|w| dx = [G - v_r F]/r^2.
        """
        a = self.p.a
        k = -0.5 * RHO * self.p.crossflow_cd * self.p.diameter_m
        if abs(r) * a < 1e-6 * max(abs(vr), 1e-9):          # r ~ 0: w is constant along the hull
            return k * vr * abs(vr) * 2 * a, k * r * (abs(vr) * 4 * a ** 3 / 3)
        w1, w0 = vr + a * r, vr - a * r
        F1, F0 = w1 * w1 * abs(w1) / 3, w0 * w0 * abs(w0) / 3
        G1, G0 = w1 ** 3 * abs(w1) / 4, w0 ** 3 * abs(w0) / 4
        return k * (F1 - F0) / r, k * ((G1 - G0) - vr * (F1 - F0)) / (r * r)

    def dynamics(self, eta, nu, delta: float, rpm: float, current) -> tuple:
        """(eta_dot, nu_dot) for rudder/thrust angle delta (rad, + turns left) and propeller rpm."""
        p = self.p
        u, v, r = nu[0], nu[1], nu[2]
        c, s = math.cos(eta[2]), math.sin(eta[2])
        # current in the body frame; its body-frame derivative (irrotational, constant in earth frame)
        uc = c * current[0] + s * current[1]
        vc = -s * current[0] + c * current[1]
        ur, vr = u - uc, v - vc
        Ur2 = ur * ur + vr * vr
        Ur = math.sqrt(Ur2)
        U = math.hypot(u, v)
        m11, m22, m66 = self._mdiag
        # C_RB + C_A (3-DOF, diagonal mass matrices); the yaw Munk moment is omitted (module docstring)
        cor_x = -self._m_a22 * vr * r
        cor_y = self._m_a11 * ur * r
        fade = math.exp(-3.0 * Ur)
        X = -0.5 * RHO * self.S * self.CD0 * ur * abs(ur) - m11 / p.T_surge_s * ur * fade - cor_x
        Y_cf, N_cf = self._crossflow(vr, r)
        Y = Y_cf - m22 / p.T_sway_s * vr * fade - cor_y
        N = N_cf - m66 / p.T_yaw_s * r * fade
        T = self.thrust(rpm, U)
        if p.actuator == "rudder":
            q = 0.5 * RHO * Ur2 * p.rudder_area_m2 * p.rudder_cl
            lift = -q * delta                       # at the stern, x = -a: + delta turns the bow left
            X += T - q * delta * delta
            Y += lift
            N += -p.a * lift
        else:   # thrust vector at the stern: + delta pushes the stern right, turning the bow left
            Y_act = -T * math.sin(delta)
            X += T * math.cos(delta)
            Y += Y_act
            N += -p.a * Y_act
        # M is diagonal here (x_g = 0), so M^-1 tau is a division; plus the current's body-frame rate
        nu_dot = (X / m11 + r * vc, Y / m22 - r * uc, N / m66)
        eta_dot = (c * u - s * v, s * u + c * v, r)
        return eta_dot, nu_dot

    def _rk4(self, h: float, delta: float, rpm: float, current) -> None:
        """One classical Runge-Kutta step of (eta, nu), in plain floats (a mission makes millions)."""
        e0, n0 = self.eta, self.nu
        f = self.dynamics
        k1e, k1n = f(e0, n0, delta, rpm, current)
        e1 = [e0[i] + 0.5 * h * k1e[i] for i in range(3)]
        n1 = [n0[i] + 0.5 * h * k1n[i] for i in range(3)]
        k2e, k2n = f(e1, n1, delta, rpm, current)
        e2 = [e0[i] + 0.5 * h * k2e[i] for i in range(3)]
        n2 = [n0[i] + 0.5 * h * k2n[i] for i in range(3)]
        k3e, k3n = f(e2, n2, delta, rpm, current)
        e3 = [e0[i] + h * k3e[i] for i in range(3)]
        n3 = [n0[i] + h * k3n[i] for i in range(3)]
        k4e, k4n = f(e3, n3, delta, rpm, current)
        self.eta = np.array([e0[i] + h / 6.0 * (k1e[i] + 2 * k2e[i] + 2 * k3e[i] + k4e[i]) for i in range(3)])
        self.nu = np.array([n0[i] + h / 6.0 * (k1n[i] + 2 * k2n[i] + 2 * k3n[i] + k4n[i]) for i in range(3)])

    # ------------------------------------------------------------------ open loop and autopilots
    def rpm_for_speed(self, speed_m_s: float) -> float:
        """Propeller rpm whose steady straight-line surge speed is speed_m_s (bisection on thrust = drag)."""
        drag = 0.5 * RHO * self.S * self.CD0 * speed_m_s ** 2
        lo, hi = 0.0, 4.0 * self.p.rpm_max
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self.thrust(mid, speed_m_s) < drag:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def run_open_loop(self, seconds: float, delta: float, rpm: float, current=(0.0, 0.0)) -> np.ndarray:
        """Integrate with fixed actuators; returns the (x, y) track at every substep."""
        h = 1.0 / self.substep_hz
        n = int(round(seconds * self.substep_hz))
        cur = (float(current[0]), float(current[1]))
        track = np.empty((n, 2))
        for k in range(n):
            self._rk4(h, delta, rpm, cur)
            track[k] = self.eta[:2]
        return track

    @property
    def xy(self) -> np.ndarray:
        return self.eta[:2].copy()

    @property
    def heading(self) -> float:
        return float(self.eta[2])

    @property
    def speed(self) -> float:
        return float(math.hypot(self.nu[0], self.nu[1]))

    def step(self, dt_s: float, course_rad: float, current_m_s=(0.0, 0.0)) -> np.ndarray:
        """One mission step: a carrot waypoint carrot_m along course_rad, LOS + heading PID + speed PI."""
        p = self.p
        carrot = self.eta[:2] + p.carrot_m * np.array([math.cos(course_rad), math.sin(course_rad)])
        cur = (float(current_m_s[0]), float(current_m_s[1]))
        h = 1.0 / self.substep_hz
        for _ in range(max(1, int(round(dt_s * self.substep_hz)))):
            los = math.atan2(carrot[1] - self.eta[1], carrot[0] - self.eta[0])   # line of sight
            e = float(wrap_angle(los - self.eta[2]))
            self._e_int = float(np.clip(self._e_int + e * h, -1.0, 1.0))
            delta = p.heading_kp * e + p.heading_ki * self._e_int - p.heading_kd * self.nu[2]
            if abs(delta) > p.delta_max_rad:
                delta = math.copysign(p.delta_max_rad, delta)
                self._e_int -= e * h               # anti-windup: hold the integral while saturated
            ev = self.speed_setpoint - self.nu[0]
            self._speed_int = float(np.clip(self._speed_int + ev * h, -5.0, 5.0))
            rpm_ff = self.rpm_for_speed_cached()
            self.rpm = float(np.clip(rpm_ff + p.speed_kp * ev + p.speed_ki * self._speed_int, 0.0, p.rpm_max))
            self.delta = delta
            self._rk4(h, delta, self.rpm, cur)
        return self.xy

    def rpm_for_speed_cached(self) -> float:
        if getattr(self, "_rpm_ff_for", None) != self.speed_setpoint:
            self._rpm_ff = self.rpm_for_speed(self.speed_setpoint)
            self._rpm_ff_for = self.speed_setpoint
        return self._rpm_ff


def steady_turn_radius(params: AUVParams, rpm: float, delta_rad: float, seconds: float = 200.0,
                       substep_hz: float = 20.0) -> tuple[float, float]:
    """(turning radius m, steady speed m/s) with fixed rudder and rpm, from the last turn's circle."""
    auv = AUV3DOF(params, (0.0, 0.0), 0.0, speed_m_s=0.0, substep_hz=substep_hz)
    auv.nu[:] = 0.0
    track = auv.run_open_loop(seconds, delta_rad, rpm)
    tail = track[len(track) // 2:]
    # algebraic circle fit: x^2 + y^2 + D x + E y + F = 0
    A = np.column_stack([tail[:, 0], tail[:, 1], np.ones(len(tail))])
    bvec = -(tail[:, 0] ** 2 + tail[:, 1] ** 2)
    (D, E, F), *_ = np.linalg.lstsq(A, bvec, rcond=None)
    radius = math.sqrt(max(D * D / 4 + E * E / 4 - F, 0.0))
    return radius, auv.speed


def steady_speed(params: AUVParams, rpm: float, seconds: float = 200.0) -> float:
    auv = AUV3DOF(params, (0.0, 0.0), 0.0, speed_m_s=0.0)
    auv.nu[:] = 0.0
    auv.run_open_loop(seconds, 0.0, rpm)
    return auv.speed


def calibrate_crossflow(params: AUVParams, turn_radius_m: float, speed_m_s: float = 1.0) -> AUVParams:
    """params with crossflow_cd chosen (bisection) so the full-deflection turn at speed_m_s has turn_radius_m."""
    probe = AUV3DOF(params, (0.0, 0.0), 0.0, speed_m_s)
    rpm = probe.rpm_for_speed(speed_m_s)
    lo, hi = 0.05, 20.0
    for _ in range(18):
        mid = math.sqrt(lo * hi)
        r, _ = steady_turn_radius(replace(params, crossflow_cd=mid), rpm, params.delta_max_rad, seconds=120.0)
        if r < turn_radius_m:
            lo = mid      # more cross-flow drag resists the turn: a wider circle
        else:
            hi = mid
    return replace(params, crossflow_cd=math.sqrt(lo * hi))
