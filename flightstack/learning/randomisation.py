"""Domain randomisation for the batched training simulator: how far each vehicle's figures, its command
latency and its state estimate may stray from the nominal model.

Physical figures are scaled per vehicle by a factor drawn uniformly from ``[1 − f, 1 + f]`` (``f`` the
``*_frac`` field), independently per figure and per inertia axis, at every reset of that vehicle. The
command latency is a whole number of :meth:`BatchedQuad.step` calls drawn uniformly from
``latency_steps`` (inclusive).

The estimate a policy sees is truth plus an estimator-error model: position, velocity and attitude
errors are first-order Gauss–Markov processes (stationary 1σ ``*_sigma``, correlation time ``*_tau_s``,
like an EKF's slowly wandering error), the body rate a white noise (a gyro after bias removal).
Defaults are of the size the stack's filter shows in a still-air SITL hover (estimate − truth over 20 s
at 5 m, seeds 1–3): position RMS 0.03–0.12 m north/east and 0.09–0.36 m down, wandering over 2–4 s;
velocity 0.01–0.03 m/s over 1–3 s; attitude 0.1–0.7° over 1–2 s; body rate 0.0028 rad/s white.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace


@dataclass(frozen=True)
class Randomisation:
    mass_frac: float = 0.2
    inertia_frac: float = 0.2               # per axis
    thrust_coeff_frac: float = 0.1
    moment_coeff_frac: float = 0.1
    motor_tau_frac: float = 0.2             # spin-up and spin-down time constants, drawn separately
    rotor_drag_frac: float = 0.2
    latency_steps: tuple[int, int] = (1, 2)  # min, max whole physics steps a motor command is held back
    pos_sigma_m: float = 0.08               # north and east
    pos_down_sigma_m: float = 0.2
    pos_tau_s: float = 3.0
    vel_sigma_mps: float = 0.02             # per axis
    vel_tau_s: float = 1.5
    att_sigma_rad: float = 0.005            # ≈ 0.3°, per body axis, a small rotation of the body
    att_tau_s: float = 1.5
    rate_sigma_radps: float = 0.0028        # white, per axis and per step (the gyro's 400 Hz noise)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "latency_steps":
                continue
            value = getattr(self, f.name)
            if value < 0 or (f.name.endswith("_frac") and value >= 1.0):
                raise ValueError(f"Randomisation.{f.name} = {value} out of range")
            if f.name.endswith("_tau_s") and value <= 0:
                raise ValueError(f"Randomisation.{f.name} must be > 0")
        lo, hi = self.latency_steps
        if not 0 <= lo <= hi or int(lo) != lo or int(hi) != hi:
            raise ValueError(f"Randomisation.latency_steps {self.latency_steps} must be whole, 0 <= min <= max")
        object.__setattr__(self, "latency_steps", (int(lo), int(hi)))     # a TOML list or floats → ints

    @classmethod
    def none(cls) -> "Randomisation":
        """The nominal vehicle exactly: no scaling, no latency, no estimator error."""
        return cls(**{f.name: 0.0 for f in fields(cls) if f.name.endswith("_frac") or "_sigma_" in f.name},
                   latency_steps=(0, 0))

    def without_estimate_noise(self) -> "Randomisation":
        """The same physics randomisation, with the estimate equal to truth."""
        return replace(self, **{f.name: 0.0 for f in fields(self) if "_sigma_" in f.name})

    @property
    def has_estimate_noise(self) -> bool:
        return any(getattr(self, f.name) > 0.0 for f in fields(self) if "_sigma_" in f.name)
