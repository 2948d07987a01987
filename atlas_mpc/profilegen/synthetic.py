"""Synthetic cueing profiles: idealised manoeuvres and test signals (NumPy only).

Each profile is made consistent by construction: the vehicle's attitude and
acceleration in a ground frame are specified, and the specific force follows as
``f_B = R_vᵀ (a − g_G)`` with the angular velocity the derivative of the attitude.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from atlas_mpc.config import GRAVITY
from atlas_mpc.profilegen.writer import write_profile_csv

RATE_HZ = 100.0


def smoothstep(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    """C¹ ramp from 0 (t ≤ t0) to 1 (t ≥ t0 + duration), raised-cosine shaped."""
    s = np.clip((t - t0) / duration, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


def _time(duration: float) -> np.ndarray:
    return np.arange(round(duration * RATE_HZ) + 1) / RATE_HZ


def car_braking(decel: float = 8.0, speed_kmh: float = 100.0) -> dict:
    """Hard braking at ``decel`` [m/s²] from ``speed_kmh`` to standstill, with body dive.

    Cruise for 2 s, brake with a 0.3 s jerk-limited onset, hold the deceleration
    until the car stops (about 3.5 s from 100 km/h), release over 0.2 s as it stops,
    then stand for 4 s. The body pitches nose-down by 0.004 rad per m/s² of
    deceleration (second-order suspension response, 1.5 Hz, ζ = 0.7).
    """
    t = _time(12.0)
    v0 = speed_kmh / 3.6
    onset, rise = 2.0, 0.3
    t_stop = onset + rise / 2 + v0 / decel  # mean of the raised-cosine onset
    a_x = -decel * (smoothstep(t, onset, rise) - smoothstep(t, t_stop - 0.1, 0.2))
    # suspension: θ'' = ω_n² (k a − θ) − 2 ζ ω_n θ'
    wn, zeta, k = 2 * np.pi * 1.5, 0.7, -0.004
    theta, dtheta = np.zeros_like(t), np.zeros_like(t)
    h = 1.0 / RATE_HZ
    for i in range(1, t.size):
        acc = wn**2 * (k * a_x[i - 1] - theta[i - 1]) - 2 * zeta * wn * dtheta[i - 1]
        dtheta[i] = dtheta[i - 1] + h * acc
        theta[i] = theta[i - 1] + h * dtheta[i]
    # nose-down is positive pitch about +Y (left) in FLU: braking (a_x < 0) → θ > 0
    f = np.column_stack(
        [
            a_x * np.cos(theta) - GRAVITY * np.sin(theta),
            np.zeros_like(t),
            a_x * np.sin(theta) + GRAVITY * np.cos(theta),
        ]
    )
    w = np.column_stack([np.zeros_like(t), dtheta, np.zeros_like(t)])
    meta = {
        "source": "synthetic",
        "model": "point-mass car with second-order pitch dive",
        "manoeuvre": f"braking {decel:g} m/s^2 from {speed_kmh:g} km/h to standstill",
    }
    return {"t": t, "f": f, "w": w, "meta": meta, "extra": {"theta": theta}}


def aircraft_roll_360(rate_deg_s: float = 180.0) -> dict:
    """A full 360° aileron roll at ``rate_deg_s`` peak roll rate, at 1 g lift.

    Level flight for 2 s, roll-rate onset over 0.4 s, constant rate, 0.4 s stop at
    360°, then 4 s level. The pilot's specific force stays ``[0, 0, g]`` in body
    axes (lift along body z; an idealisation of the load factor).
    """
    t = _time(2.0 + 0.4 + 360.0 / rate_deg_s - 0.4 + 0.4 + 4.0)
    r = np.radians(rate_deg_s)
    ramp = 0.4
    t_hold = 2.0 * np.pi / r - ramp  # so that ∫p dt = 2π with raised-cosine ramps
    p = r * (smoothstep(t, 2.0, ramp) - smoothstep(t, 2.0 + ramp + t_hold, ramp))
    f = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, GRAVITY)])
    w = np.column_stack([p, np.zeros_like(t), np.zeros_like(t)])
    phi = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) / RATE_HZ)])
    meta = {
        "source": "synthetic",
        "model": "rigid aircraft, constant 1 g lift",
        "manoeuvre": f"360 deg aileron roll at {rate_deg_s:g} deg/s",
    }
    return {"t": t, "f": f, "w": w, "meta": meta, "extra": {"phi": phi}}


GENERATORS: dict[str, Callable[[], dict]] = {
    "car_braking": car_braking,
    "aircraft_roll_360": aircraft_roll_360,
}


def write_all(out_dir: str | Path) -> list[Path]:
    """Write every synthetic profile to ``out_dir``; returns the paths."""
    paths = []
    for name, gen in GENERATORS.items():
        d = gen()
        paths.append(
            write_profile_csv(
                Path(out_dir) / f"{name}.csv",
                d["t"],
                d["f"],
                d["w"],
                {"name": name, **d["meta"]},
                d.get("extra"),
            )
        )
    return paths
