"""Policies for the runtime tests, built in the test itself: linear networks whose weights are the PID's
own proportional gains (so the policy flies like a P cascade), and faulty variants of them."""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from flightstack.control.attitude import attitude_error_rotvec
from flightstack.control.mixer import QuadMixer
from flightstack.control.thrust_vector import attitude_from_accel, limit_tilt
from flightstack.frames import quat_from_dcm
from flightstack.params import ParamStore
from flightstack.policy.mlp import Mlp
from flightstack.policy.policy import Policy
from flightstack.policy.policy_file import make_card, policy_net, save_policy

AXES = ("RLL", "PIT", "YAW")


def _inertia(p: ParamStore) -> np.ndarray:
    return np.array([p["FRAME_IXX"], p["FRAME_IYY"], p["FRAME_IZZ"]])


def p_cascade_weights(params: ParamStore, span: str) -> tuple[np.ndarray, np.ndarray]:
    """(W, b) of ``action = W @ obs + b`` reproducing the PID's P terms: for ``attitude..rate``
    τ = I·k_rate·(k_att·e_att + ψ̇_ff·ẑ − ω), for ``rate..rate`` τ = I·k_rate·(ω_sp − ω); thrust passes."""
    p = params
    k_rate = np.array([p[f"ATC_RAT_{a}_P"] for a in AXES])
    gain = _inertia(p) * k_rate
    if span == "attitude..rate":             # obs: att_err(3) rate(3) thrust_sp yaw_rate_ff prev(4)
        k_att = np.array([p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], p["ATC_ANG_YAW_P"]])
        w = np.zeros((4, 12))
        w[:3, :3] = np.diag(gain * k_att)
        w[:3, 3:6] = -np.diag(gain)
        w[2, 7] = gain[2]
        w[3, 6] = 1.0
    elif span == "rate..rate":               # obs: rate_err(3) rate(3) thrust_sp prev(4)
        w = np.zeros((4, 11))
        w[:3, :3] = np.diag(gain)
        w[3, 6] = 1.0
    else:
        raise ValueError(span)
    return w, np.zeros(4)


def linear_policy_file(path, params: ParamStore, span: str = "attitude..rate", name: str = "p_cascade",
                       thrust_bias: float | None = None, rate_hz: float = 100.0, vehicle: str = "quad"):
    """Write the P-cascade policy as a one-layer network (no hidden layer, no output activation).
    ``thrust_bias``: replace the thrust row by this constant (a full-thrust fixture)."""
    card = make_card(name, span, "torque_thrust", vehicle=vehicle, rate_hz=rate_hz, hidden=(),
                     output_activation="none",
                     provenance={"trainer": "tests/policy_fixtures.py", "method": "PID P gains copied"})
    w, b = p_cascade_weights(params, span)
    if thrust_bias is not None:
        w[3, :] = 0.0
        b[3] = thrust_bias
    net = Mlp(card["observation"]["size"], 4, [], output_activation="none")
    with torch.no_grad():
        net.layers[0].weight.copy_(torch.tensor(w, dtype=torch.float32))
        net.layers[0].bias.copy_(torch.tensor(b, dtype=torch.float32))
    save_policy(path, card, net)
    return path


class NanAfter(Policy):
    """Flies like ``base`` for ``calls`` inference calls, then outputs NaN."""

    def __init__(self, base: Policy, calls: int):
        super().__init__(base.card, base.net, base.path)
        self.calls_left = calls

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.calls_left -= 1
        return super().act(obs) if self.calls_left >= 0 else np.full(self.action_size, np.nan)


class Slow(Policy):
    """Flies like ``base`` but each of its next ``slow_calls`` calls really takes ``delay_s`` longer (it sleeps)."""

    def __init__(self, base: Policy, delay_s: float, slow_calls: float = math.inf):
        super().__init__(base.card, base.net, base.path)
        self.delay_s = delay_s
        self.slow_calls = slow_calls

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.slow_calls > 0:
            self.slow_calls -= 1
            time.sleep(self.delay_s)
        return super().act(obs)


class HeadingFrameCascade(Policy):
    """A position-span policy computed from its observation alone (``position_v1``): the PID's P terms
    (position → velocity → attitude, and for ``motors`` the rate loop and the mixer) redone in the heading
    frame the builder presents, with a fixed hover thrust. No integrators: it holds a hover, with a
    small steady offset, which is all the runtime tests ask of it."""

    def __init__(self, params: ParamStore, output: str, hover_thrust: float):
        card = make_card(f"heading_cascade_{output}", "position..mixer" if output == "motors" else "position..rate",
                         output, hidden=(), output_activation="none",
                         provenance={"trainer": "tests/policy_fixtures.py", "method": "PID P terms, by hand"})
        super().__init__(card, policy_net(card, Mlp(card["observation"]["size"], 4, [], output_activation="none")))
        p = params
        self.k_pos = np.array([p["PSC_POSXY_P"], p["PSC_POSXY_P"], p["PSC_POSZ_P"]])
        self.k_vel = np.array([p["PSC_VELXY_P"], p["PSC_VELXY_P"], p["PSC_VELZ_P"]])
        self.k_att = np.array([p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], p["ATC_ANG_YAW_P"]])
        self.torque_gain = _inertia(p) * np.array([p[f"ATC_RAT_{a}_P"] for a in AXES])
        self.tilt_max_rad = math.radians(p["ANGLE_MAX"])
        self.hover_thrust = hover_thrust
        self.mixer = QuadMixer(p)

    def act(self, obs: np.ndarray) -> np.ndarray:
        att = obs[:9].reshape(3, 3)
        pos_err, vel_err, rate = obs[9:12], obs[12:15], obs[15:18]
        accel = limit_tilt(self.k_vel * (self.k_pos * pos_err + vel_err), self.tilt_max_rad)
        quat_sp, thrust = attitude_from_accel(accel, 0.0, self.hover_thrust)
        rate_sp = self.k_att * np.array(attitude_error_rotvec(quat_from_dcm(att), quat_sp))
        if self.span.output == "rate_setpoint":
            return np.append(rate_sp, thrust)
        return self.mixer.mix(thrust, self.torque_gain * (rate_sp - rate), in_flight=True)
