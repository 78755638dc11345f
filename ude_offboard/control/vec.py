"""3-vector arithmetic on tuples: of floats (one vehicle) or of numpy arrays of shape (N,)
(N vehicles, structure of arrays; control/elementwise.py).

The control core runs at 200 Hz on small companion computers; numpy costs about ten
times more than plain floats on 3-vectors, so the core works on tuples throughout, and a
campaign hands the same functions arrays instead of floats (docs/design.md §14).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ude_offboard.control.elementwise import isfinite, ndarray, sqrt

Vec3 = tuple[float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)

COMPONENTS = (0, 1, 2)  # the indices of a 3-vector, for the per-axis loops of the laws


def vec3(v: Sequence[float]) -> Vec3:
    """Coerce any length-3 sequence of numbers to a float tuple (ValueError otherwise);
    components that are arrays (a batch of vehicles) are kept as they are."""
    if len(v) != 3:
        raise ValueError(f"expected a 3-vector, found length {len(v)}")
    a, b, c = v
    if a.__class__ is ndarray:
        return (a, b, c)
    return (float(a), float(b), float(c))


def add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(k: float, a: Vec3) -> Vec3:
    return (k * a[0], k * a[1], k * a[2])


def mul(a: Vec3, b: Vec3) -> Vec3:
    """Component-wise product (the paper's circled dot)."""
    return (a[0] * b[0], a[1] * b[1], a[2] * b[2])


def dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec3, b: Vec3) -> Vec3:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def norm(a: Vec3) -> float:
    return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def is_finite(values: Sequence[float]) -> bool:
    """No NaN or infinity among the values (their sum is finite: a NaN or an infinity makes
    it NaN or infinite; one pass in C, which the 200 Hz step needs). Values so large that
    their sum overflows count as not finite, which is what a controller wants of them.
    For a batch, a mask: which vehicles' values are all finite."""
    s = sum(values)
    if s.__class__ is ndarray:
        return isfinite(s)
    return math.isfinite(s)
