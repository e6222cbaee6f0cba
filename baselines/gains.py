"""Gain sets of the adaptive controller (``baselines.adaptive``).

``K`` is the manifold gain of eq. (27), ``diag(K_xi, K_theta, K_phi)`` in SI units of the
``q`` coordinates (N s/m, N m s/rad, N m s/rad). The adaptation gain ``Gamma`` of eq. (28)
is given one of two ways:

* ``adaptation_gain``: the diagonal of ``Gamma`` itself, one entry per parameter. This is
  how the paper states its gains.
* ``adaptation_rate``: relative rates ``rho``, one per parameter (or one for all), in 1/J.
  The controller then uses ``Gamma_jj = rho_j * Theta_nominal_j**2``. With that scaling
  ``d(Theta_hat_j / Theta_nominal_j)/dt = -rho_j * (Theta_nominal_j Y_j) . s``: every
  parameter's *relative* change is driven by the power its own term would do on the
  manifold error, whatever its units and magnitude. Masses near 1 kg and inertias near
  1e-3 kg m^2 then adapt at comparable relative rates (docs/design.md trap 5); a single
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
        adaptation_gain: the paper's ``Gamma``: absolute adaptation gains, one per
            parameter, or None.
        adaptation_rate: relative adaptation rates (1/J), one per parameter or a single
            number for all, or None. Exactly one of ``adaptation_gain`` and
            ``adaptation_rate`` is given; all zeros (``adaptation_rate=0``) switches
            adaptation off (a fixed-parameter controller).
        parameterisation: ``"full"`` (P = 7) or ``"paper"`` (P = 3); see
            ``baselines.dynamics``.
        initial_factor: ``Theta_hat(0) = initial_factor * Theta_nominal`` unless the
            controller is given an explicit initial estimate.
    """

    K: tuple[float, float, float]
    adaptation_gain: tuple[float, ...] | None = None
    adaptation_rate: float | tuple[float, ...] | None = None
    parameterisation: str = "full"
    initial_factor: float = 1.5

    def __post_init__(self) -> None:
        K = convert(tuple[float, float, float], self.K, "K")
        for k in K:
            check_positive("K", k)
        if (self.adaptation_gain is None) == (self.adaptation_rate is None):
            raise ConfigError("give exactly one of adaptation_gain (absolute) and adaptation_rate (relative)")
        name, values = (("adaptation_gain", self.adaptation_gain) if self.adaptation_gain is not None
                        else ("adaptation_rate", self.adaptation_rate))
        values = convert(tuple[float, ...], (values,) if isinstance(values, int | float) else values, name)
        for g in values:
            check_range(name, g, 0.0, math.inf)
        check_choice("parameterisation", self.parameterisation, ("full", "paper"))
        check_positive("initial_factor", self.initial_factor)

    def replace(self, **changes) -> Gains:
        from dataclasses import replace

        return replace(self, **changes)


PAPER_GAINS = Gains(K=(0.002, 0.006, 0.01), adaptation_gain=(0.3, 0.5, 0.2),
                    parameterisation="paper")
"""The paper's gains (sec. VI): ``K = diag(0.002, 0.006, 0.01)``, ``Gamma = diag(0.3, 0.5,
0.2)`` on its P = 3 parameters (core mass, core inertia, arm mass). They were chosen for
the Webots Pheeno; what they do on this robot is in docs/controller.md."""

DEFAULT_GAINS = Gains(K=(3.0, 0.3, 0.02), adaptation_rate=30.0, parameterisation="full")
"""Tuned defaults: ``K = diag(3, 0.3, 0.02)``, relative ``adaptation_rate = 30 /J`` on all seven
parameters, ``Theta_hat(0) = 1.5 x nominal``.

Chosen by sweeps on the paper scenario's layouts; the sweep, its counts and the reasons
behind each value are in docs/controller.md. ``K_xi`` must exceed ``0.5 f_xi`` (a 1.5 x
friction estimate feeds back ``+0.5 f_xi xi_dot``), and ``K_theta dt / (I_t + I_arm)``
must stay below 2 at ``dt = 10 ms``."""

FIXED_GAINS = DEFAULT_GAINS.replace(adaptation_rate=0.0, initial_factor=1.0)
"""The default ``K`` with adaptation off and the exact nominal parameters: a fixed,
model-based controller. (Adaptation off with the default 1.5 x initial estimate is
unstable: the over-estimated friction feeds back faster than ``K_xi`` damps.)"""

NO_ADAPT_GAINS = DEFAULT_GAINS.replace(adaptation_rate=0.0)
"""The ablation of the adaptation law alone: the default ``K`` and the same 1.5 x initial
estimate, with ``Gamma = 0``."""

GAIN_PRESETS = {"default": DEFAULT_GAINS, "paper": PAPER_GAINS, "fixed": FIXED_GAINS,
                "no-adapt": NO_ADAPT_GAINS}
"""Names accepted by ``AdaptiveController.for_env(env, "NAME")`` (and so by the CLI's
``adaptive:NAME`` policy spec)."""
