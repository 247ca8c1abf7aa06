"""A learned residual on top of the identified rigid-body model: what :class:`QuadModel`'s physics leaves
out (on the Hummingbird: fuselage drag and the rotors' rolling moment; on a real vehicle whatever else),
learned from the same logs as the identification — estimate, IMU, commands — as body-axis accelerations::

    specific force       = f_nominal(QuadModel) + r_f(x)
    angular acceleration = α_nominal(QuadModel) + r_α(x)

with ``x`` = (body air velocity from the estimate, body rate from the gyro, rotor speeds from the commands
through the identified lag) and ``r`` a small MLP (torch). :func:`open_loop` replays motor commands
through :class:`BatchedQuad` built from the model, adding the residual every step, for comparisons
with the real (or simulated) vehicle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from flightstack.learning.batched_quad import BatchedQuad, quat_to_matrix
from flightstack.learning.quad_model import QuadModel
from flightstack.learning.sysid import Identification, SysidData, body_velocity, lowpass, motor_lag
from flightstack.policy.mlp import Mlp

FEATURES = 10                   # body velocity (3), body rate (3), rotor speed / top speed (4)
OUTPUTS = 6                     # specific force (3, m/s²), angular acceleration (3, rad/s²), body FRD
_FEATURE_SCALE = (3.0,) * 3 + (2.0,) * 3 + (1.0,) * 4    # m/s, rad/s, fraction: inputs of order one


def nominal_accelerations(model: QuadModel, rotor_speed_radps: np.ndarray, vel_body_mps: np.ndarray,
                          rate_frd_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(specific force, angular acceleration), body FRD, (n, 3) each, of the model's physics: thrust and
    rotor drag over mass; rotor torques (with the rotor drag at the hubs in yaw, ``−c_d l² Σω r``) and
    ``−ω × Iω`` over inertia (plus frame, 0 and 2 CCW)."""
    t = model.thrust_coeff * rotor_speed_radps ** 2
    drag = -model.rotor_drag_coeff * rotor_speed_radps.sum(axis=1)
    sf = np.stack([drag * vel_body_mps[:, 0], drag * vel_body_mps[:, 1], -t.sum(axis=1)], axis=1) / model.mass_kg
    arm, inertia = model.arm_length_m, np.asarray(model.inertia_kgm2)
    torque = np.stack([arm * (t[:, 3] - t[:, 1]), arm * (t[:, 0] - t[:, 2]),
                       model.moment_coeff_m * (t[:, 0] + t[:, 2] - t[:, 1] - t[:, 3])
                       + drag * arm * arm * rate_frd_radps[:, 2]], axis=1)
    gyroscopic = np.cross(rate_frd_radps, rate_frd_radps * inertia)
    return sf, (torque - gyroscopic) / inertia


def residual_samples(data: SysidData, ident: Identification, flight: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(features (n, 10), targets (n, 6)) of the airborne steps of ``data``, flight ``flight`` of those
    ``ident`` was fitted to: what the IMU measured in response to each step, less the identified
    accelerometer bias, minus what the identified model predicts for it. Targets are low-pass filtered
    (zero phase) like the identification's angular acceleration."""
    model, dt = ident.model(), data.dt_s
    delay = round(ident.delay_s / dt)
    w = motor_lag(data.motor, ident.motor_tau_up_s, ident.motor_tau_down_s, dt) * model.max_rotor_speed_radps
    v = body_velocity(data.quat, data.vel_ned_mps)
    gyro = data.gyro_frd_radps
    alpha = np.diff(gyro, axis=0, prepend=gyro[:1]) / dt              # row r: (g[r] − g[r−1]) / dt
    n = len(gyro) - delay                                             # step j answered in row j + delay
    sf_nom, alpha_nom = nominal_accelerations(model, w[:n], v[:n], gyro[:n])
    measured = np.concatenate([data.accel_frd_mps2[delay:] - ident.accel_bias_frd_mps2[flight], alpha[delay:]],
                              axis=1)
    target = lowpass(measured - np.concatenate([sf_nom, alpha_nom], axis=1), dt)
    use = data.airborne[:n] & data.airborne[delay:]
    return features(v[:n], gyro[:n], w[:n] / model.max_rotor_speed_radps)[use], target[use]


def features(vel_body_mps: np.ndarray, rate_frd_radps: np.ndarray, rotor_frac: np.ndarray) -> np.ndarray:
    return np.concatenate([vel_body_mps, rate_frd_radps, rotor_frac], axis=1)


class ResidualDynamics(nn.Module):
    """Features → residual (specific force, angular acceleration), physical units."""

    def __init__(self, hidden: Sequence[int] = (64, 64), target_scale: Sequence[float] = (1.0,) * OUTPUTS):
        super().__init__()
        self.net = Mlp(FEATURES, OUTPUTS, hidden, activation="tanh", output_activation="none")
        self.register_buffer("feature_scale", torch.tensor(_FEATURE_SCALE, dtype=torch.float32))
        self.register_buffer("target_scale", torch.tensor(list(target_scale), dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x / self.feature_scale) * self.target_scale


def train_residual(samples: Sequence[tuple[np.ndarray, np.ndarray]], seed: int = 0, iterations: int = 1500,
                   batch: int = 512, lr: float = 3e-3, hidden: Sequence[int] = (64, 64)) -> ResidualDynamics:
    """Fit a :class:`ResidualDynamics` to ``(features, targets)`` of one or more flights (Adam, MSE on
    targets scaled to unit spread); the same seed gives the same network."""
    x = torch.tensor(np.concatenate([f for f, _ in samples]), dtype=torch.float32)
    y = torch.tensor(np.concatenate([t for _, t in samples]), dtype=torch.float32)
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)                                      # the layers' initial weights
    net = ResidualDynamics(hidden, y.std(dim=0).clamp_min(1e-6).tolist())
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, iterations)
    for _ in range(iterations):
        idx = torch.randint(len(x), (batch,), generator=generator)
        loss = (((net(x[idx]) - y[idx]) / net.target_scale) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
    return net.eval()


@torch.no_grad()
def open_loop(quad: BatchedQuad, commands: torch.Tensor,
              residual: ResidualDynamics | None = None) -> dict[str, torch.Tensor]:
    """Replay ``commands`` [steps, N, 4] from ``quad``'s present state, adding the residual's
    accelerations every step when given. Returns the states after each step, ``[steps, N, k]``:
    ``pos_ned_m``, ``vel_ned_mps``, ``quat``, ``rate_frd_radps``."""
    out: dict[str, list[torch.Tensor]] = {"pos_ned_m": [], "vel_ned_mps": [], "quat": [], "rate_frd_radps": []}
    dt = quad.dt_s
    for cmd in commands:
        quad.step(cmd)
        if residual is not None:
            r = residual(torch.cat([_to_body(quad.quat, quad.vel_ned_mps), quad.rate_frd_radps,
                                    quad.rotor_speed_radps / quad.max_rotor_speed_radps], dim=1))
            quad.vel_ned_mps.add_(_to_world(quad.quat, r[:, :3]), alpha=dt)
            quad.rate_frd_radps.add_(r[:, 3:], alpha=dt)
        for name in out:
            out[name].append(getattr(quad, name).clone())
    return {name: torch.stack(v) for name, v in out.items()}


def _to_body(q: torch.Tensor, v_ned: torch.Tensor) -> torch.Tensor:
    return torch.einsum("nji,nj->ni", quat_to_matrix(q), v_ned)


def _to_world(q: torch.Tensor, v_frd: torch.Tensor) -> torch.Tensor:
    return torch.einsum("nij,nj->ni", quat_to_matrix(q), v_frd)
