"""The steering angle implied by the tractor's motion, against the steering bound phi_max.

A car-like tractor with rear-axle speed v and turn rate omega = theta0' steers its front wheels
by phi with tan(phi) = l0 omega / v (kinematics (1); errata: omega is a state, so
phi = atan(l0 omega / v)).  The paper bounds omega by omega_max = v_max tan(phi_max) / l0 (the
S2 barrier), which bounds phi only at full speed: at |v| < v_max the same omega needs a larger
angle, and from rest (v = 0, omega != 0) it would need 90 degrees.  So phi is reported, not
enforced.

Convention: phi = atan2(l0 omega, v) folded into [-90, 90] degrees by adding or subtracting 180
degrees, i.e. atan(l0 omega / v) for v != 0: the angle of the front wheels against the heading,
forwards or reversing (a reversing tractor turning left steers right, phi < 0).  At v = 0 it is
+-90 degrees (the sign of omega), and 0 when v = omega = 0.
"""

from __future__ import annotations

import math

import numpy as np


def implied_steering_angle(v: np.ndarray, omega: np.ndarray, l0: float) -> np.ndarray:
    """phi (radians, in [-pi/2, pi/2]) for each (v, omega); see the module docstring."""
    phi = np.arctan2(l0 * np.asarray(omega, dtype=np.float64), np.asarray(v, dtype=np.float64))
    phi = np.where(phi > math.pi / 2, phi - math.pi, phi)
    return np.where(phi < -math.pi / 2, phi + math.pi, phi)


def steering_report(t: np.ndarray, v: np.ndarray, omega: np.ndarray, l0: float, phi_max: float) -> dict:
    """Largest |phi| along a recorded run, when it happened, and the time spent with |phi| > phi_max.

    The time is summed over record intervals (trapezoid rule on the indicator |phi| > phi_max), so
    its resolution is the record interval.
    """
    t = np.asarray(t, dtype=np.float64)
    phi = np.abs(implied_steering_angle(v, omega, l0))
    if len(phi) == 0:
        return {"max_implied_steering_deg": None, "time_of_max_implied_steering": None,
                "time_beyond_phi_max": 0.0, "phi_max_deg": math.degrees(phi_max)}
    k = int(np.argmax(phi))
    beyond = (phi > phi_max).astype(np.float64)
    time_beyond = float(np.sum(0.5 * (beyond[1:] + beyond[:-1]) * np.diff(t))) if len(t) > 1 else 0.0
    return {
        "max_implied_steering_deg": math.degrees(float(phi[k])),
        "time_of_max_implied_steering": float(t[k]),
        "time_beyond_phi_max": time_beyond,
        "phi_max_deg": math.degrees(phi_max),
    }
