"""The operations of the control core that are not arithmetic, for one vehicle or for many.

Every law of the core is written once, on 3-vectors and quaternions held as tuples. A tuple
whose components are floats is one vehicle; a tuple whose components are numpy arrays of
shape (N,) is N vehicles (structure of arrays): `+ - * /`, comparisons and `abs` already work
on both. What does not is here: square roots and trigonometry (math vs numpy), selection
instead of `if` on data, clipping, minimum and maximum, and the logic of boolean masks.

Two ways to dispatch, both on the argument's class:
- the functions below test it on every call (floats take `math` and plain Python, arrays
  numpy; a mix goes to numpy): for code off the 200 Hz path;
- `ops(x)` returns one of two namespaces, SCALAR (math's functions, and plain Python for
  selection, clip, minimum and maximum) or BATCH (numpy's), once per function: the cascade
  step's laws use it, so a float costs an attribute lookup rather than a test of its class
  (`benchmarks/step_time.py`).
Logic on conditions is written with `&`, `|` and `^ True` (not), which mean the same on
Python bools and on the numpy masks the comparisons of arrays give; `+ 0.0` and `x 1.0`
are exact, so a condition can also gate a term as a 0/1 factor (docs/design.md §14).
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

ndarray = np.ndarray
Real = Any  # float, or an ndarray of shape (N,): one vehicle or N


def is_batch(x: object) -> bool:
    """True for an array (N vehicles), False for a float (one)."""
    return x.__class__ is ndarray


def sqrt(x: Real) -> Real:
    return np.sqrt(x) if x.__class__ is ndarray else math.sqrt(x)


def sin(x: Real) -> Real:
    return np.sin(x) if x.__class__ is ndarray else math.sin(x)


def cos(x: Real) -> Real:
    return np.cos(x) if x.__class__ is ndarray else math.cos(x)


def exp(x: Real) -> Real:
    return np.exp(x) if x.__class__ is ndarray else math.exp(x)


def acos(x: Real) -> Real:
    return np.arccos(x) if x.__class__ is ndarray else math.acos(x)


def atan2(y: Real, x: Real) -> Real:
    if y.__class__ is ndarray or x.__class__ is ndarray:
        return np.arctan2(y, x)
    return math.atan2(y, x)


def isfinite(x: Real) -> Any:
    return np.isfinite(x) if x.__class__ is ndarray else math.isfinite(x)


def where(cond: Any, a: Real, b: Real) -> Real:
    """`a if cond else b`, per element for a mask."""
    if cond.__class__ is ndarray:
        return np.where(cond, a, b)
    return a if cond else b


def clip(x: Real, lo: Real, hi: Real) -> Real:
    """x limited to [lo, hi] (lo <= hi); NaN stays NaN."""
    if x.__class__ is ndarray or lo.__class__ is ndarray or hi.__class__ is ndarray:
        return np.minimum(np.maximum(x, lo), hi)
    return lo if x < lo else hi if x > hi else x


def minimum(a: Real, b: Real) -> Real:
    if a.__class__ is ndarray or b.__class__ is ndarray:
        return np.minimum(a, b)
    return a if a < b else b


def maximum(a: Real, b: Real) -> Real:
    if a.__class__ is ndarray or b.__class__ is ndarray:
        return np.maximum(a, b)
    return a if a > b else b


def not_(c: Any) -> Any:
    """Logical not of a bool or a mask (`~` on a Python bool is an integer)."""
    return ~c if c.__class__ is ndarray else not c


def any_(c: Any) -> bool:
    """True if the condition holds for one vehicle at least."""
    return bool(c.any()) if c.__class__ is ndarray else bool(c)


def all_(c: Any) -> bool:
    """True if the condition holds for every vehicle."""
    return bool(c.all()) if c.__class__ is ndarray else bool(c)


def sign_nonnegative(x: Real) -> Real:
    """+1.0 for x >= 0, else -1.0 (a sign with 0 counted positive)."""
    if x.__class__ is ndarray:
        return np.where(x >= 0.0, 1.0, -1.0)
    return 1.0 if x >= 0.0 else -1.0


def _where_scalar(cond: object, a: float, b: float) -> float:
    return a if cond else b


def _clip_scalar(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


# min and max of two floats exactly as the builtins choose (the first on a tie or a NaN),
# in a third of the builtins' time: they parse their arguments as an iterable or keywords.
def _min_scalar(a: float, b: float) -> float:
    return b if b < a else a


def _max_scalar(a: float, b: float) -> float:
    return b if b > a else a


SCALAR = SimpleNamespace(sqrt=math.sqrt, sin=math.sin, cos=math.cos, exp=math.exp,
                         atan2=math.atan2, acos=math.acos, isfinite=math.isfinite,
                         minimum=_min_scalar, maximum=_max_scalar, where=_where_scalar,
                         clip=_clip_scalar, batch=False)
BATCH = SimpleNamespace(sqrt=np.sqrt, sin=np.sin, cos=np.cos, exp=np.exp,
                        atan2=np.arctan2, acos=np.arccos, isfinite=np.isfinite,
                        minimum=np.minimum, maximum=np.maximum, where=np.where, clip=clip,
                        batch=True)


def ops(x: object) -> SimpleNamespace:
    """BATCH for an array, SCALAR otherwise: the primitives for the vehicles x stands for."""
    return BATCH if x.__class__ is ndarray else SCALAR
