"""Reference trajectories r_d(t) with their time derivatives ṙ_d(t), vectorized over t."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wipmpc.errors import ConfigError
from wipmpc.references.base import MAX_SPEED, Reference, check_speed, register


@register("sine")
@dataclass(frozen=True)
class Sine(Reference):
    """Ground sine (Sect. V-A): x_d = x0 + speed t, y_d = y0 + amplitude sin(2π (x_d − x0) / wavelength).

    Attributes:
        speed: Forward speed along x [m/s].
        amplitude: Lateral amplitude [m].
        wavelength: Wavelength along x [m].
        start: (x0, y0) [m].
    """

    speed: float = 0.3
    amplitude: float = 0.2
    wavelength: float = 1.0
    start: tuple[float, float] = (0.0, 0.0)
    dim: int = field(default=2, init=False)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r_d(t), ṙ_d(t)), each of shape (len(t), m)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = 2 * np.pi / self.wavelength
        s = self.speed * t
        ks = k * s
        r, rd = np.empty((t.size, 2)), np.empty((t.size, 2))
        r[:, 0] = self.start[0] + s
        r[:, 1] = self.start[1] + self.amplitude * np.sin(ks)
        rd[:, 0] = self.speed
        rd[:, 1] = self.amplitude * k * self.speed * np.cos(ks)
        return r, rd

    @classmethod
    def check_params(cls, params: dict[str, Any], error: Callable[[str, str], ConfigError]) -> None:
        """Its peak speed, at a zero crossing: speed √(1 + (2π A / λ)²), within the bound."""
        ref = cls(**params)
        speed = abs(ref.speed) * math.hypot(1.0, 2 * math.pi * ref.amplitude / ref.wavelength)
        check_speed(speed, "speed" if abs(ref.speed) > MAX_SPEED else "wavelength", error)


@register("circle")
@dataclass(frozen=True)
class Circle(Reference):
    """Circle at constant speed in a plane through ``center`` (ground circle when m = 2).

    Attributes:
        center: Centre, 2-D (ground) or 3-D [m].
        radius: Radius [m].
        period: Time of one turn [s]; negative turns clockwise.
        phase: Angle at t = 0 [rad], measured from the first in-plane axis.
        normal: For a 3-D circle, the axis "x", "y" or "z" normal to its plane.
    """

    center: tuple[float, ...] = (0.0, 0.0)
    radius: float = 0.5
    period: float = 10.0
    phase: float = 0.0
    normal: str = "z"

    @property
    def dim(self) -> int:  # type: ignore[override]
        """The task dimension m: that of the centre (2 on the ground, 3 for a hand)."""
        return len(self.center)

    def _axes(self) -> tuple[int, int]:
        if self.dim == 2:
            return 0, 1
        return {"x": (1, 2), "y": (0, 2), "z": (0, 1)}[self.normal]

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r_d(t), ṙ_d(t)), each of shape (len(t), m)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = 2 * np.pi / self.period
        ang = self.phase + w * t
        i, j = self._axes()
        r = np.tile(np.asarray(self.center, dtype=float), (t.size, 1))
        rd = np.zeros_like(r)
        r[:, i] += self.radius * np.cos(ang)
        r[:, j] += self.radius * np.sin(ang)
        rd[:, i] = -self.radius * w * np.sin(ang)
        rd[:, j] = self.radius * w * np.cos(ang)
        return r, rd

    @classmethod
    def check_params(cls, params: dict[str, Any], error: Callable[[str, str], ConfigError]) -> None:
        """Its speed 2π r / |period| within the bound."""
        ref = cls(**params)
        check_speed(2 * math.pi * ref.radius / abs(ref.period), "period", error)


@register("helix")
@dataclass(frozen=True)
class Helix(Reference):
    """Helix about a vertical axis: a horizontal circle whose height rises steadily.

    Attributes:
        center: (x, y) of the axis [m].
        radius: Radius [m].
        period: Time of one turn [s]; negative turns clockwise.
        phase: Angle at t = 0 [rad], from the x axis.
        z_start: Height at t = 0 [m].
        rise_per_turn: Height gained per turn [m] (negative descends).
    """

    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.2
    period: float = 5.0
    phase: float = 0.0
    z_start: float = 0.85
    rise_per_turn: float = 0.05
    dim: int = field(default=3, init=False)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r_d(t), ṙ_d(t)), each of shape (len(t), m)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = 2 * np.pi / self.period
        ang = self.phase + w * t
        rise = self.rise_per_turn / abs(self.period)
        cos, sin = np.cos(ang), np.sin(ang)
        r, rd = np.empty((t.size, 3)), np.empty((t.size, 3))
        r[:, 0] = self.center[0] + self.radius * cos
        r[:, 1] = self.center[1] + self.radius * sin
        r[:, 2] = self.z_start + rise * t
        rd[:, 0] = -self.radius * w * sin
        rd[:, 1] = self.radius * w * cos
        rd[:, 2] = rise
        return r, rd

    @classmethod
    def check_params(cls, params: dict[str, Any], error: Callable[[str, str], ConfigError]) -> None:
        """Its speed, the circle's 2π r / |period| and the rise's, within the bound."""
        ref = cls(**params)
        check_speed(math.hypot(2 * math.pi * ref.radius, ref.rise_per_turn) / abs(ref.period), "period", error)


@register("setpoint")
@dataclass(frozen=True)
class SetPoint(Reference):
    """A fixed target (ground point or hand position), reached from wherever the robot starts.

    Attributes:
        target: The point, 2-D or 3-D [m].
    """

    target: tuple[float, ...] = (1.0, 0.0)

    @property
    def dim(self) -> int:  # type: ignore[override]
        """The task dimension m: that of the target (2 on the ground, 3 for a hand)."""
        return len(self.target)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r_d(t), ṙ_d(t)), each of shape (len(t), m)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        r = np.tile(np.asarray(self.target, dtype=float), (t.size, 1))
        return r, np.zeros_like(r)


@register("line")
@dataclass(frozen=True)
class Line(Reference):
    """A straight line at constant velocity, with an optional sinusoid superposed on it.

    r_d(t) = start + velocity t + amplitude sin(2π t / period + phase): with the default zero
    amplitude a plain line (e.g. a hand carried level while the robot drives); with an amplitude
    across the velocity, a sine drawn along the line (e.g. vertical hand strokes while driving).

    Attributes:
        start: r_d(0) without the sinusoid, 2-D (ground) or 3-D [m].
        velocity: Constant velocity of the line [m/s], as many entries as ``start``.
        amplitude: Amplitude of the sinusoid along each axis [m], as many entries as ``start``.
        period: Period of the sinusoid [s].
        phase: Phase of the sinusoid at t = 0 [rad] (0: it starts at the line, rising).
    """

    start: tuple[float, ...] = (0.0, 0.0)
    velocity: tuple[float, ...] = (0.0, 0.0)
    amplitude: tuple[float, ...] = ()
    period: float = 1.0
    phase: float = 0.0

    @property
    def dim(self) -> int:  # type: ignore[override]
        """The task dimension m: that of the start (2 on the ground, 3 for a hand)."""
        return len(self.start)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r_d(t), ṙ_d(t)), each of shape (len(t), m)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        v = np.asarray(self.velocity, dtype=float)
        r = np.asarray(self.start, dtype=float)[None, :] + t[:, None] * v[None, :]
        rd = np.tile(v, (t.size, 1))
        if len(self.amplitude):
            a = np.asarray(self.amplitude, dtype=float)
            w = 2 * np.pi / self.period
            ang = w * t + self.phase
            r += np.sin(ang)[:, None] * a[None, :]
            rd += (w * np.cos(ang))[:, None] * a[None, :]
        return r, rd

    @classmethod
    def check_params(cls, params: dict[str, Any], error: Callable[[str, str], ConfigError]) -> None:
        """Its peak speed, at most |velocity| + 2π |amplitude| / |period|, within the bound."""
        ref = cls(**params)
        amplitude = math.sqrt(sum(a * a for a in ref.amplitude)) if ref.amplitude else 0.0
        speed = math.sqrt(sum(v * v for v in ref.velocity)) + 2 * math.pi * amplitude / abs(ref.period)
        check_speed(speed, "period" if amplitude else "velocity", error)
