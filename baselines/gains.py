"""Gain sets of the adaptive controller (``baselines.adaptive``).

``K`` is the manifold gain of eq. (27), ``diag(K_xi, K_theta, K_phi)`` in SI units of the
``q`` coordinates (N s/m, N m s/rad, N m s/rad). The adaptation gain ``Gamma`` of eq. (28)
is given one of two ways:

* ``Gamma``: the diagonal of ``Gamma`` itself, one entry per parameter. This is how the
  paper states its gains.
* ``gamma``: relative rates, one per parameter (or one for all), in 1/J. The controller
  then uses ``Gamma_jj = gamma_j * Theta_nominal_j**2``. With that scaling
  ``d(Theta_hat_j / Theta_nominal_j)/dt = -gamma_j * (Theta_nominal_j Y_j) . s``: every
  parameter's *relative* change is driven by the power its own term would do on the
  manifold error, whatever its units and magnitude. Masses near 1 kg and inertias near
  1e-3 kg m^2 then adapt at comparable relative rates (docs/DESIGN.md trap 5); a single
  absolute ``Gamma`` either leaves the inertias frozen or makes them run away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from transport_env.errors import ConfigError, check_choice, check_positive, check_range, convert


@dataclass(frozen=True)
class Gains:
    """One gain set.

    Attributes:
        K: ``(K_xi, K_theta, K_phi)``, positive.
        Gamma: absolute adaptation gains, one per parameter, or None.
        gamma: relative adaptation rates (1/J), one per parameter or a single number
            for all, or None. Exactly one of ``Gamma`` and ``gamma`` is given; all
            zeros (``gamma=0``) switches adaptation off (a fixed-parameter controller).
        parameterisation: ``"full"`` (P = 7) or ``"paper"`` (P = 3); see
            ``baselines.dynamics``.
        initial_factor: ``Theta_hat(0) = initial_factor * Theta_nominal`` unless the
            controller is given an explicit initial estimate.
    """

    K: tuple[float, float, float]
    Gamma: tuple[float, ...] | None = None
    gamma: float | tuple[float, ...] | None = None
    parameterisation: str = "full"
    initial_factor: float = 1.5

    def __post_init__(self) -> None:
        K = convert(tuple[float, float, float], self.K, "K")
        for k in K:
            check_positive("K", k)
        if (self.Gamma is None) == (self.gamma is None):
            raise ConfigError("give exactly one of Gamma (absolute) and gamma (relative)")
        name, values = ("Gamma", self.Gamma) if self.Gamma is not None else ("gamma", self.gamma)
        values = convert(tuple[float, ...], (values,) if isinstance(values, int | float) else values, name)
        for g in values:
            check_range(name, g, 0.0, math.inf)
        check_choice("parameterisation", self.parameterisation, ("full", "paper"))
        check_positive("initial_factor", self.initial_factor)

    def replace(self, **changes) -> Gains:
        from dataclasses import replace

        return replace(self, **changes)


PAPER_GAINS = Gains(K=(0.002, 0.006, 0.01), Gamma=(0.3, 0.5, 0.2), parameterisation="paper")
"""The paper's gains (sec. VI): ``K = diag(0.002, 0.006, 0.01)``, ``Gamma = diag(0.3, 0.5,
0.2)`` on its P = 3 parameters (core mass, core inertia, arm mass). They were chosen for
the Webots Pheeno; see ``DEFAULT_GAINS`` for what they do on this robot."""

DEFAULT_GAINS = Gains(K=(3.0, 0.3, 0.02), gamma=30.0, parameterisation="full")
"""Tuned defaults: ``K = diag(3, 0.3, 0.02)``, relative ``gamma = 30 /J`` on all seven
parameters, ``Theta_hat(0) = 1.5 x nominal``.

How they were chosen: sweeps on the paper scenario (8 robots, 1 kg / 0.33 kg m^2 disk,
0.2 m/s at 30 deg, ``layout="random"``, 30 s, ``Theta_hat(0) = 1.5 x`` nominal, the
controller's default switches), counting layouts that converge (speed within 2 %,
direction within 1 deg, pushers at 30 deg and pullers at -150 deg within 2 deg):

* ``K_xi``: friction is compensated along the measured speed (eq. 26), so a 1.5 x
  friction estimate feeds back ``+0.5 f_xi xi_dot``; ``K_xi`` must exceed
  ``0.5 f_xi = 2.2 N s/m`` or the speed runs away before adaptation catches up
  (``K = (1, 0.1, 0.02)`` without the ramp: 2 of 10 layouts). ``K_xi = 3`` and ``5`` did equally well (19/20).
* ``K_theta``: 0.1 converged in 13 of 20 layouts, 0.3 in 18 of 20 (seeds 0-19) and
  19 of 20 (seeds 20-39), 0.6 in 19 of 20; 1.0 in none (the discrete-time loop gain
  ``K_theta dt / (I_t + I_arm)`` passes 2 at ``dt = 10 ms``). 0.3 keeps a 2 x margin.
* ``K_phi``: 0.01 and 0.02 alike (19/20); the free arm's ``I_arm = 2e-4 kg m^2`` caps
  it near ``2 I_arm / dt = 0.04``.
* ``gamma``: 10, 30 and 100 all converged in 18 of 20 layouts, with median convergence
  times 4.1, 3.6 and 2.8 s; 30 is the middle. The scaling, not the value, is what
  matters: one absolute ``Gamma`` for all parameters cannot suit both ``f_xi = 4.4`` and
  ``I_arm = 2e-4``.
* The switches of ``AdaptiveController`` matter as much: with these gains, dropping the
  parameter bounds and adaptation freeze (pure eq. 28) left 9 of 20 layouts converging,
  dropping the speed ramp 8 of 20.

With these values 37 of the 40 layouts of seeds 0-39 converged, in a median 3.1-3.6 s;
the 3 failures were arms held at a joint limit (docs/DESIGN.md trap 6)."""

FIXED_GAINS = DEFAULT_GAINS.replace(gamma=0.0, initial_factor=1.0)
"""The default ``K`` with adaptation off and the exact nominal parameters: a fixed,
model-based controller. (Adaptation off with the default 1.5 x initial estimate is
unstable: the over-estimated friction feeds back faster than ``K_xi`` damps.)"""

NO_ADAPT_GAINS = DEFAULT_GAINS.replace(gamma=0.0)
"""The ablation of the adaptation law alone: the default ``K`` and the same 1.5 x initial
estimate, with ``Gamma = 0``."""

GAIN_PRESETS = {"default": DEFAULT_GAINS, "paper": PAPER_GAINS, "fixed": FIXED_GAINS,
                "no-adapt": NO_ADAPT_GAINS}
"""Names accepted by ``AdaptiveController.for_env(env, "NAME")`` (and so by the CLI's
``adaptive:NAME`` policy spec)."""
