"""Small profiles and configurations for fast closed-loop tests."""

from __future__ import annotations

import dataclasses

import numpy as np

from atlas_mpc.config import Config, MpcParams
from atlas_mpc.profilegen.synthetic import smoothstep
from atlas_mpc.profiles import Profile


def fast_config(horizon_steps: int = 10, **mpc) -> Config:
    """Default platform and weights, shorter horizon (tests only)."""
    return dataclasses.replace(Config(), mpc=MpcParams(horizon_steps=horizon_steps, **mpc))


def roll_step_profile(duration: float = 3.0, rate: float = 2.5, dt: float = 0.05) -> Profile:
    """Level 1 g with a fast roll-rate onset at 0.5 s to ``rate`` [rad/s]: demands more
    torque than friction allows, so the skid constraints must become active."""
    t = np.arange(round(duration / dt) + 1) * dt
    w = np.column_stack([rate * smoothstep(t, 0.5, 0.1), np.zeros_like(t), np.zeros_like(t)])
    f = np.tile([0.0, 0.0, 9.80665], (t.size, 1))
    return Profile(t=t, f_ref=f, omega_ref=w, path="roll_step.csv")
