"""Update laws of a Lagrange multiplier: plain dual ascent and the PID Lagrangian.

A cost-constrained agent maximises ``E[return]`` subject to ``J_C <= budget`` by
training on the penalised reward ``(r - lam * c) / (1 + lam)`` while a controller moves
the multiplier ``lam`` after every rollout from the measured cost ``J_C``. Both laws
here are plain arithmetic on floats, with no training library, so they can be tested
against hand-computed sequences (``tests/gym/agents/test_multiplier.py``).

:class:`DualAscent` is the projected gradient step on the dual (Ray, Achiam and Amodei
2019, PPO-Lagrangian): ``lam <- max(0, lam + lr * (J_C - budget))``. It is an integral
controller only, so ``lam`` lags the cost and overshoots: it keeps rising while the cost
is above the budget and falls only once the cost is below it.

:class:`PIDLagrangian` is Stooke, Achiam and Abbeel (ICML 2020), *Responsive Safety in
Reinforcement Learning by PID Lagrangian Methods*, Algorithm 2, with the smoothing of
their implementation as OmniSafe carries it (``omnisafe/common/pid_lagrange.py``):

- error ``delta = J_C - budget``;
- integral ``I <- max(0, I + ki * delta)`` (anti-windup: never below 0);
- proportional ``P <- a_p * P + (1 - a_p) * delta`` (an exponential moving average);
- derivative on the smoothed cost ``D <- a_d * D + (1 - a_d) * J_C``, taken against its
  value ``d_delay`` updates ago and only when it rises: ``max(0, D - D_{k - d_delay})``;
- ``lam = min(lam_max, max(0, kp * P + I + kd * max(0, D - D_{k - d_delay})))``.

The proportional and derivative terms damp the multiplier: ``P`` raises it as soon as
the cost exceeds the budget and drops it as soon as the cost falls below, and ``D``
pushes against a rising cost before the integral has wound up, so ``lam`` swings less
than the integral alone.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass
class DualAscent:
    """``lam <- max(0, lam + lr * (J_C - budget))``.

    Args:
        lr: Step size per unit of cost excess.
        initial: The multiplier before the first update.
    """

    lr: float
    initial: float = 0.0
    multiplier: float = field(init=False)

    def __post_init__(self) -> None:
        self.multiplier = float(self.initial)

    def update(self, cost: float, budget: float) -> float:
        """Move the multiplier for a measured ``cost`` against ``budget``; the new value."""
        self.multiplier = max(0.0, self.multiplier + self.lr * (cost - budget))
        return self.multiplier


@dataclass
class PIDLagrangian:
    """The PID Lagrangian multiplier (module docstring for the law).

    Args:
        kp: Proportional gain (per unit of cost excess).
        ki: Integral gain (per unit of cost excess and update).
        kd: Derivative gain (per unit of cost rise over ``d_delay`` updates).
        d_delay: Updates between the two smoothed costs the derivative compares.
        p_ema: Smoothing of the proportional term's error (0: none).
        d_ema: Smoothing of the derivative term's cost (0: none).
        initial: The integral's initial value (the multiplier before any cost is seen).
        maximum: Cap of the multiplier.
    """

    kp: float
    ki: float
    kd: float
    d_delay: int = 10
    p_ema: float = 0.95
    d_ema: float = 0.95
    initial: float = 0.0
    maximum: float = 100.0
    multiplier: float = field(init=False)
    _integral: float = field(init=False, repr=False)
    _p: float = field(init=False, repr=False)
    _d: float = field(init=False, repr=False)
    _past_d: deque[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.multiplier = float(self.initial)
        self._integral = float(self.initial)
        self._p = 0.0
        self._d = 0.0
        self._past_d = deque([0.0], maxlen=self.d_delay)

    def update(self, cost: float, budget: float) -> float:
        """Move the multiplier for a measured ``cost`` against ``budget``; the new value."""
        delta = float(cost) - float(budget)
        self._integral = max(0.0, self._integral + self.ki * delta)
        self._p = self.p_ema * self._p + (1.0 - self.p_ema) * delta
        self._d = self.d_ema * self._d + (1.0 - self.d_ema) * float(cost)
        rise = max(0.0, self._d - self._past_d[0])
        raw = self.kp * self._p + self._integral + self.kd * rise
        self.multiplier = min(self.maximum, max(0.0, raw))
        self._past_d.append(self._d)
        return self.multiplier


@dataclass
class AnnealedBudget:
    """A budget that falls linearly from the first measured cost to ``final``.

    A curriculum for a constrained agent: at the start the budget is the cost the
    untrained policy collects (so the multiplier stays at 0 while the policy learns to
    reach goals), and over ``steps`` training steps it falls to ``final``; with
    ``steps=0``, or a first cost already within ``final``, it is ``final`` throughout.

    Args:
        final: The budget from ``steps`` on.
        steps: Training steps of the fall.
    """

    final: float
    steps: int = 0
    start: float | None = field(default=None, init=False)

    def at(self, step: int, cost: float) -> float:
        """The budget at training ``step``; ``cost`` (the measured cost) fixes the start at
        the first call."""
        if self.steps <= 0:
            return self.final
        if self.start is None:
            self.start = max(float(cost), self.final)
        fraction = min(1.0, step / self.steps)
        return self.start + (self.final - self.start) * fraction
