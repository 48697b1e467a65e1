"""Froude scaling between the simulated (model) scale and the reported (ship) scale.

For the same fluid, model 1:lambda -> ship: lengths x lambda, times and velocities
x sqrt(lambda), pressures x lambda, accelerations x 1 (sec. 2 of the paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Froude:
    lam: float = 1.0

    @property
    def length(self) -> float:
        return self.lam

    @property
    def time(self) -> float:
        return math.sqrt(self.lam)

    @property
    def velocity(self) -> float:
        return math.sqrt(self.lam)

    @property
    def pressure(self) -> float:
        return self.lam

    def to_ship(self, value: float, kind: str) -> float:
        return value * getattr(self, kind)

    def to_model(self, value: float, kind: str) -> float:
        return value / getattr(self, kind)

    @property
    def label(self) -> str:
        return "ship scale" if self.lam > 1.0 else "simulated scale"
