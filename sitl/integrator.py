"""Fixed-step classical Runge-Kutta (RK4) on states given as sequences of components.

A state is a list of components, each a float (one vehicle) or a numpy array of N values
(a batch): the same step serves both.  After each step the quaternion components are
renormalised, which keeps ``|q| = 1`` to rounding error (the drift is bounded in the tests).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

State = list[Any]
Derivative = Callable[..., Sequence[Any]]


def rk4_step(f: Derivative, y: Sequence[Any], h: float, *args: Any) -> State:
    """One RK4 step of ``y' = f(y, *args)`` with the inputs ``args`` held over the step."""
    hh = 0.5 * h
    k1 = f(y, *args)
    k2 = f([a + hh * b for a, b in zip(y, k1, strict=True)], *args)
    k3 = f([a + hh * b for a, b in zip(y, k2, strict=True)], *args)
    k4 = f([a + h * b for a, b in zip(y, k3, strict=True)], *args)
    h6 = h / 6.0
    return [
        a + h6 * (b1 + 2.0 * (b2 + b3) + b4)
        for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
    ]


@functools.lru_cache(maxsize=8)
def unrolled_rk4(n: int) -> Callable[..., State]:
    """:func:`rk4_step` for states of ``n`` components, written out (compiled once per ``n``).

    The same operations in the same order, so the same results to the bit, without the
    per-component loops (about 3 us less per step of the 17 quadrotor states).
    """
    def names(letter: str) -> str:
        return "".join(f"{letter}{i}, " for i in range(n))

    def stage(step: str, k: str) -> str:
        return ", ".join(f"y{i} + {step} * {k}{i}" for i in range(n))

    final = ", ".join(f"y{i} + h6 * (a{i} + 2.0 * (b{i} + c{i}) + d{i})" for i in range(n))
    source = (f"def rk4(f, y, h, *args):\n"
              f"    {names('y')}= y\n"
              f"    hh = 0.5 * h\n"
              f"    {names('a')}= f(y, *args)\n"
              f"    {names('b')}= f([{stage('hh', 'a')}], *args)\n"
              f"    {names('c')}= f([{stage('hh', 'b')}], *args)\n"
              f"    {names('d')}= f([{stage('h', 'c')}], *args)\n"
              f"    h6 = h / 6.0\n"
              f"    return [{final}]\n")
    scope: dict[str, Any] = {}
    exec(compile(source, f"<rk4 of {n} components>", "exec"), scope)  # noqa: S102
    rk4: Callable[..., State] = scope["rk4"]
    return rk4


def renormalise_quaternion(y: State, start: int) -> State:
    """Divide the four components ``y[start:start+4]`` by their norm, in place."""
    q0, q1, q2, q3 = y[start : start + 4]
    inv = (q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3) ** -0.5
    y[start] = q0 * inv
    y[start + 1] = q1 * inv
    y[start + 2] = q2 * inv
    y[start + 3] = q3 * inv
    return y
