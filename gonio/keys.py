"""The types of scene keys: each check returns the clean value or raises ValueError("must be ...").

:mod:`gonio.scene` gives every key of a scene file one of these, with its
default; the message of the ValueError says what is allowed, and the scene
names the key and the value before it (DESIGN §6).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any


def integer(lo: int, hi: int | None = None) -> Callable[[Any], int]:
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
            rng = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise ValueError(f"must be an integer {rng}")
        return v

    return check


def integer_or(word: str, lo: int, hi: int) -> Callable[[Any], int | str]:
    """An integer in [lo, hi], or the one string ``word`` (a value the run works out itself)."""
    count = integer(lo, hi)

    def check(v):
        if v == word:
            return v
        try:
            return count(v)
        except ValueError:
            raise ValueError(f"must be an integer in [{lo}, {hi}] or {word!r}") from None

    return check


def real(lo: float = -math.inf, hi: float = math.inf, lo_open=False, hi_open=False) -> Callable[[Any], float]:
    def check(v):
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
        ok = ok and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
        if not ok:
            left, right = "(" if lo_open else "[", ")" if hi_open else "]"
            raise ValueError(f"must be a number in {left}{lo}, {hi}{right}")
        return float(v)

    return check


def one_or_pair(check: Callable, what: str) -> Callable:
    def check_pair(v):
        if isinstance(v, list):
            if len(v) != 2:
                raise ValueError(f"must be {what} or a pair [x, y] of them")
            return [check(x) for x in v]
        return check(v)

    return check_pair


def choice(*allowed: str) -> Callable[[Any], str]:
    def check(v):
        if v not in allowed:
            raise ValueError(f"must be one of {', '.join(map(repr, allowed))}")
        return v

    return check


def string(v):
    if not isinstance(v, str) or not v:
        raise ValueError("must be a non-empty string")
    return v


def direction_list(v):
    ok = isinstance(v, list) and len(v) > 0
    ok = ok and all(
        isinstance(p, list)
        and len(p) == 2
        and all(not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) for x in p)
        for p in v
    )
    if not ok or any(not 0 <= p[0] < 90 for p in v):
        raise ValueError("must be a non-empty list of [theta_deg, phi_deg] pairs with 0 <= theta < 90")
    return [[float(x) for x in p] for p in v]


def is_number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def ior(v):
    """A positive number, a list of numbers (one per channel, or [n, k]), or [n, k] pairs (conductors)."""
    if is_number(v) and v > 0:
        return float(v)
    if isinstance(v, list) and v and all(is_number(x) and x >= 0 for x in v) and v[0] > 0:
        return [float(x) for x in v]
    pairs = isinstance(v, list) and v and all(isinstance(p, list) and len(p) == 2 for p in v)
    if pairs and all(is_number(n) and n > 0 and is_number(k) and k >= 0 for n, k in v):
        return [[float(n), float(k)] for n, k in v]
    raise ValueError("must be a positive number, a list of them (one per channel), or [n, k] pairs")


def boolean(v):
    if not isinstance(v, bool):
        raise ValueError("must be true or false")
    return v


def reflectance(v):
    """A reflectance in [0, 1], or a list of them (one per channel)."""
    if is_number(v) and 0 <= v <= 1:
        return float(v)
    if isinstance(v, list) and v and all(is_number(x) and 0 <= x <= 1 for x in v):
        return [float(x) for x in v]
    raise ValueError("must be a reflectance in [0, 1] or a list of them (one per channel)")


def theta_range(v):
    """[lo, hi] in degrees, 0 <= lo < hi <= 90."""
    ok = isinstance(v, list) and len(v) == 2 and all(is_number(x) for x in v)
    if not ok or not 0 <= v[0] < v[1] <= 90:
        raise ValueError("must be [lo, hi] in degrees with 0 <= lo < hi <= 90")
    return [float(x) for x in v]


def channel_list(v):
    """ "rgb" or a list of distinct wavelengths in nm."""
    if v == "rgb":
        return v
    ok = isinstance(v, list) and 0 < len(v) <= 1000 and all(is_number(x) and 100 <= x <= 100_000 for x in v)
    if not ok or len(set(v)) != len(v):
        raise ValueError('must be "rgb" or a list of distinct wavelengths in nm (100 to 100000)')
    return [float(x) for x in v]


positive = real(0.0, lo_open=True)
positive_or_pair = one_or_pair(positive, "a positive number")
cells_per_side = one_or_pair(integer(1, 1 << 16), "a positive integer")


def resolution_value(v):
    """N, [n_theta, n_phi], or a Klems basis' name (checked against the scheme later)."""
    return v if isinstance(v, str) else cells_per_side(v)


grid_size = one_or_pair(integer(2, 1 << 16), "an integer >= 2")
degrees = real(-360.0, 360.0)
facet_angle = one_or_pair(real(0.0, 90.0, hi_open=True), "degrees in [0, 90)")
