"""Tiny NumPy/CasADi dispatch so that each model function is written once.

A model function calls these helpers instead of ``np.*`` or ``ca.*``. With only
NumPy (or Python float) inputs they return NumPy arrays of shape ``(n,)``; when any
input is a CasADi ``SX``/``MX``/``DM`` they return CasADi column vectors. Constant
matrices (geometry, inertia) are always NumPy arrays.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

_CA_TYPES = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*values: Any) -> bool:
    """True when any value is a CasADi matrix (symbolic or numeric DM)."""
    for v in values:  # a plain loop: this runs on every model call of the plant
        if isinstance(v, _CA_TYPES):
            return True
    return False


def mtimes(A: Any, b: Any) -> Any:
    """Matrix product ``A @ b`` for NumPy or CasADi operands."""
    if is_symbolic(A, b):
        return ca.mtimes(
            A if is_symbolic(A) else ca.DM(np.asarray(A, dtype=float)),
            b if is_symbolic(b) else ca.DM(np.asarray(b, dtype=float)),
        )
    return np.asarray(A, dtype=float) @ np.asarray(b, dtype=float)


def cross(a: Any, b: Any) -> Any:
    """Cross product of two 3-vectors."""
    if is_symbolic(a, b):
        return ca.cross(_col(a), _col(b))
    a1, a2, a3 = np.asarray(a, dtype=float).reshape(3)
    b1, b2, b3 = np.asarray(b, dtype=float).reshape(3)
    return np.array([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1])


def solve(A: np.ndarray, b: Any) -> Any:
    """``A⁻¹ b`` for a constant NumPy matrix ``A`` and a NumPy or CasADi ``b``."""
    if is_symbolic(b):
        return ca.mtimes(ca.DM(np.linalg.inv(A)), b)
    return np.linalg.solve(A, np.asarray(b, dtype=float))


def dot(a: Any, b: Any) -> Any:
    """Inner product of two vectors."""
    if is_symbolic(a, b):
        return ca.dot(_col(a), _col(b))
    return float(np.dot(np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()))


#: Types whose values are one number each (the quaternion algebra's common case).
_SCALARS = (float, int, np.float64)


def vertcat(*items: Any) -> Any:
    """Stack scalars or vectors into one vector."""
    if is_symbolic(*items):
        return ca.vertcat(*[_col(i) for i in items])
    if all(type(i) in _SCALARS for i in items):  # numbers only: one array at once
        return np.array(items, dtype=float)
    return np.concatenate([np.atleast_1d(np.asarray(i, dtype=float)).ravel() for i in items])


def matrix(rows: list[list[Any]]) -> Any:
    """Build a matrix from nested rows of scalars (NumPy or CasADi)."""
    flat = [x for r in rows for x in r]
    if is_symbolic(*flat):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def sqrt(x: Any) -> Any:
    return ca.sqrt(x) if is_symbolic(x) else np.sqrt(x)


def sin(x: Any) -> Any:
    return ca.sin(x) if is_symbolic(x) else np.sin(x)


def cos(x: Any) -> Any:
    return ca.cos(x) if is_symbolic(x) else np.cos(x)


def atan2(y: Any, x: Any) -> Any:
    return ca.atan2(y, x) if is_symbolic(y, x) else np.arctan2(y, x)


def asin(x: Any) -> Any:
    return ca.asin(x) if is_symbolic(x) else np.arcsin(x)


def fabs(x: Any) -> Any:
    return ca.fabs(x) if is_symbolic(x) else np.abs(x)


def fmin(x: Any, y: Any) -> Any:
    """Elementwise minimum (NumPy or CasADi)."""
    return ca.fmin(x, y) if is_symbolic(x, y) else np.minimum(x, y)


def fmax(x: Any, y: Any) -> Any:
    """Elementwise maximum (NumPy or CasADi)."""
    return ca.fmax(x, y) if is_symbolic(x, y) else np.maximum(x, y)


def clip(x: Any, lo: float, hi: float) -> Any:
    return ca.fmin(ca.fmax(x, lo), hi) if is_symbolic(x) else np.clip(x, lo, hi)


def const_like(c: Any, ref: Any) -> Any:
    """The constant ``c`` as a CasADi DM column when ``ref`` is CasADi, else NumPy."""
    return _col(c) if is_symbolic(ref) else np.asarray(c, dtype=float)


def rk4(f: Any, s: Any, h: float, n: int) -> Any:
    """``n`` steps of classical RK4 of ``ṡ = f(s)`` with step ``h`` (NumPy or CasADi)."""
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + h / 2 * k1)
        k3 = f(s + h / 2 * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def _col(v: Any) -> Any:
    if is_symbolic(v):
        return v
    return ca.DM(np.asarray(v, dtype=float).reshape(-1, 1))
