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
Integrated with RK4 at `substep_hz` inside each mission step; the equations of motion, RK4 and the
autopilots are compiled with numba (_auv_kernels.py).  Guidance as on the vehicle: the
law's direction becomes a carrot waypoint `carrot_m` ahead, followed by line-of-sight steering, a
heading PID on the rudder (or thrust angle) and a speed PI on the propeller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from . import _auv_kernels as _k
from ._auv_kernels import RHO


@dataclass(frozen=True)
class AUVParams:
    """Hull, actuator and autopilot parameters (SI units)."""

    name: str
    length_m: float
    diameter_m: float
    mass_kg: float | None = None  # None: the neutrally buoyant spheroid's mass
    drag_coefficient: float = 0.42  # axial Cd on the frontal area (Allen et al. 2000)
    crossflow_cd: float = 1.0  # 2-D cross-flow drag coefficient of the hull section
    T_surge_s: float = 20.0  # low-speed linear damping time constants
    T_sway_s: float = 20.0
    T_yaw_s: float = 5.0
    actuator: str = "rudder"  # "rudder" (tail rudder) | "thrust_vector"
    rudder_area_m2: float = 0.10 * 0.05
    rudder_cl: float = 0.5  # rudder lift coefficient per rad
    delta_max_rad: float = math.radians(30.0)
    propeller_diameter_m: float = 0.14
    thrust_deduction: float = 0.1
    wake_factor: float = 0.944  # Va = wake_factor * U
    kt0: float = 0.4566  # KT at J = 0 and at J = j_max (Wageningen B3-0.718 fit)
    kt_max: float = 0.1798
    j_max: float = 0.6632
    rpm_max: float = 1525.0
    # autopilot
    heading_kp: float = 2.0
    heading_ki: float = 0.05
    heading_kd: float = 4.0
    speed_kp: float = 400.0  # rpm per (m/s) of error
    speed_ki: float = 40.0
    carrot_m: float = 10.0  # carrot distance ahead for the law's direction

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
SAM_LIKE = AUVParams(
    name="SAM-like",
    length_m=1.5,
    diameter_m=0.152,
    mass_kg=17.0,
    actuator="thrust_vector",
    delta_max_rad=math.radians(7.0),
    propeller_diameter_m=0.1,
    rpm_max=2000.0,
    crossflow_cd=0.1383,
    carrot_m=5.0,
    heading_kp=1.5,
    heading_kd=2.0,
)
# crossflow_cd = calibrate_crossflow(SAM_LIKE, SAM_TURN_RADIUS_M).crossflow_cd (checked in the tests)
MODELS = {"remus100": REMUS100, "sam": SAM_LIKE}


class AUV3DOF:
    """The manoeuvring model plus its autopilots; `step(dt, course, current)` like KinematicVehicle."""

    def __init__(
        self, params: AUVParams, xy, heading_rad: float, speed_m_s: float = 1.0, substep_hz: float = 20.0
    ) -> None:
        if substep_hz < 10:
            raise InputError(f"substep_hz must be >= 10; got {substep_hz}")
        self.p = params
        self.speed_setpoint = float(speed_m_s)
        self.substep_hz = float(substep_hz)
        a, b = params.a, params.b
        spheroid = 4.0 / 3.0 * math.pi * RHO * a * b * b
        m = params.mass_kg if params.mass_kg is not None else spheroid
        Iz = m / 5.0 * (a * a + b * b)
        e = math.sqrt(1.0 - (b / a) ** 2)
        log_term = math.log((1 + e) / (1 - e))
        alpha0 = 2 * (1 - e * e) / e**3 * (0.5 * log_term - e)
        beta0 = 1 / e**2 - (1 - e * e) / (2 * e**3) * log_term
        k1, k2 = alpha0 / (2 - alpha0), beta0 / (2 - beta0)
        k_prime = e**4 * (beta0 - alpha0) / ((2 - e * e) * (2 * e * e - (2 - e * e) * (beta0 - alpha0)))
        self.m, self.Iz = m, Iz
        self.M_RB = np.diag([m, m, Iz])
        self.M_A = np.diag([spheroid * k1, spheroid * k2, k_prime * (spheroid / 5.0 * (a * a + b * b))])
        self.M = self.M_RB + self.M_A
        self._mdiag = (float(self.M[0, 0]), float(self.M[1, 1]), float(self.M[2, 2]))
        self._m_a11 = float(m + self.M_A[0, 0])  # m + A11, m + A22 for the Coriolis terms
        self._m_a22 = float(m + self.M_A[1, 1])
        S = 0.7 * params.length_m * params.diameter_m
        self.S = S
        self.CD0 = params.drag_coefficient * math.pi * b * b / S
        self._P = pack_params(params, self)
        self._s = np.array([*np.asarray(xy, dtype=float).reshape(2), float(heading_rad), speed_m_s, 0.0, 0.0])
        self.eta = self._s[:3]  # views of the state: (x, y, psi) and (u, v, r)
        self.nu = self._s[3:]
        self._ctl = np.zeros(4)  # heading and speed integrals, rpm, delta
        self._ctl[_k.RPM] = self.rpm_for_speed(speed_m_s)

    @property
    def rpm(self) -> float:
        return float(self._ctl[_k.RPM])

    @property
    def delta(self) -> float:
        """Rudder or thrust-vector angle (rad), + turns left."""
        return float(self._ctl[_k.DELTA])

    # ------------------------------------------------------------------ equations of motion
    def thrust(self, rpm: float, U: float) -> float:
        """Propeller thrust (N) after thrust deduction; KT linear in the advance number J."""
        return _k.thrust(self._P, float(rpm), float(U))

    def dynamics(self, eta, nu, delta: float, rpm: float, current) -> tuple:
        """(eta_dot, nu_dot) for rudder/thrust angle delta (rad, + turns left) and propeller rpm."""
        d = _k.derivatives(
            self._P,
            float(eta[2]),
            float(nu[0]),
            float(nu[1]),
            float(nu[2]),
            float(delta),
            float(rpm),
            float(current[0]),
            float(current[1]),
        )
        return d[:3], d[3:]

    # ------------------------------------------------------------------ open loop and autopilots
    def rpm_for_speed(self, speed_m_s: float) -> float:
        """Propeller rpm whose steady straight-line surge speed is speed_m_s (bisection on thrust = drag)."""
        drag = 0.5 * RHO * self.S * self.CD0 * speed_m_s**2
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
        n = int(round(seconds * self.substep_hz))
        track = np.empty((n, 2))
        _k.open_loop(
            self._P,
            self._s,
            n,
            1.0 / self.substep_hz,
            float(delta),
            float(rpm),
            float(current[0]),
            float(current[1]),
            track,
        )
        return track

    @property
    def xy(self) -> np.ndarray:
        return self.eta[:2].copy()

    @property
    def position(self) -> tuple[float, float]:
        return float(self._s[0]), float(self._s[1])

    @property
    def heading(self) -> float:
        return float(self.eta[2])

    @property
    def speed(self) -> float:
        return float(math.hypot(self.nu[0], self.nu[1]))

    def step(self, dt_s: float, course_rad: float, current_m_s=(0.0, 0.0), speed_m_s: float | None = None) -> None:
        """One mission step: a carrot waypoint carrot_m along course_rad, LOS + heading PID + speed PI
        (towards speed_m_s; None: the setpoint as before)."""
        if speed_m_s is not None:
            self.speed_setpoint = float(speed_m_s)
        carrot = self.p.carrot_m
        x, y = float(self._s[0]), float(self._s[1])
        _k.guided(
            self._P,
            self._s,
            self._ctl,
            x + carrot * math.cos(course_rad),
            y + carrot * math.sin(course_rad),
            float(current_m_s[0]),
            float(current_m_s[1]),
            max(1, int(round(dt_s * self.substep_hz))),
            1.0 / self.substep_hz,
            self.speed_setpoint,
            self.rpm_for_speed_cached(),
        )

    def rpm_for_speed_cached(self) -> float:
        if getattr(self, "_rpm_ff_for", None) != self.speed_setpoint:
            self._rpm_ff = self.rpm_for_speed(self.speed_setpoint)
            self._rpm_ff_for = self.speed_setpoint
        return self._rpm_ff


def pack_params(p: AUVParams, auv: AUV3DOF) -> np.ndarray:
    """The parameter array of the compiled kernels (indices in _auv_kernels)."""
    P = np.zeros(_k.N_PARAMS)
    P[_k.M11], P[_k.M22], P[_k.M66] = auv._mdiag
    P[_k.M_A11], P[_k.M_A22] = auv._m_a11, auv._m_a22
    P[_k.DRAG_K] = -0.5 * RHO * auv.S * auv.CD0  # quadratic axial drag 1/2 rho S CD_0 u|u|
    P[_k.T_SURGE], P[_k.T_SWAY], P[_k.T_YAW] = p.T_surge_s, p.T_sway_s, p.T_yaw_s
    if p.actuator not in ("rudder", "thrust_vector"):
        raise InputError(f"AUVParams.actuator must be 'rudder' or 'thrust_vector'; got {p.actuator!r}")
    P[_k.THRUST_VECTOR] = float(p.actuator == "thrust_vector")
    P[_k.RUDDER_Q] = 0.5 * RHO * p.rudder_area_m2 * p.rudder_cl  # times U_r^2: the rudder's lift per rad
    P[_k.DELTA_MAX] = p.delta_max_rad
    P[_k.PROP_D], P[_k.THRUST_DEDUCTION], P[_k.WAKE] = p.propeller_diameter_m, p.thrust_deduction, p.wake_factor
    P[_k.KT0], P[_k.KT_MAX], P[_k.J_MAX], P[_k.RPM_MAX] = p.kt0, p.kt_max, p.j_max, p.rpm_max
    P[_k.HEADING_KP], P[_k.HEADING_KI], P[_k.HEADING_KD] = p.heading_kp, p.heading_ki, p.heading_kd
    P[_k.SPEED_KP], P[_k.SPEED_KI] = p.speed_kp, p.speed_ki
    P[_k.HALF_LENGTH] = p.a
    P[_k.CROSSFLOW_K] = -0.5 * RHO * p.crossflow_cd * p.diameter_m
    return P


def steady_turn_radius(
    params: AUVParams, rpm: float, delta_rad: float, seconds: float = 200.0, substep_hz: float = 20.0
) -> tuple[float, float]:
    """(turning radius m, steady speed m/s) with fixed rudder and rpm, from the last turn's circle."""
    auv = AUV3DOF(params, (0.0, 0.0), 0.0, speed_m_s=0.0, substep_hz=substep_hz)
    auv.nu[:] = 0.0
    track = auv.run_open_loop(seconds, delta_rad, rpm)
    tail = track[len(track) // 2 :]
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
            lo = mid  # more cross-flow drag resists the turn: a wider circle
        else:
            hi = mid
    return replace(params, crossflow_cd=math.sqrt(lo * hi))
