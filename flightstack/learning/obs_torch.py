"""Batched torch twins of the runtime's observation builders (:mod:`flightstack.policy.observations`).

Training computes the observation of thousands of vehicles at once from torch tensors; flight computes it
one vehicle at a time in numpy. These functions are the same formulas on ``[N, k]`` tensors, in the
tensors' own dtype, tested equal to the numpy builders (``tests/test_hover_env.py``), so that a policy sees
in flight exactly what it saw in training. State tensors are NED/FRD as in :mod:`flightstack.frames`:
``quat`` scalar-last, FRD→NED.

``position_v1`` serves every span that starts at the position slot: ``position..mixer`` (four motor
commands, Hwangbo et al. style) and ``position..rate`` (body rates + collective thrust); only the action
appended at the end differs.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from flightstack.learning.batched_quad import quat_to_matrix


def heading_matrix(yaw_rad: torch.Tensor) -> torch.Tensor:
    """``[N]`` yaw angles → ``[N, 3, 3]`` rotations heading frame → NED (a turn about down)."""
    c, s = torch.cos(yaw_rad), torch.sin(yaw_rad)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack((c, -s, zero, s, c, zero, zero, zero, one), dim=-1).reshape(*yaw_rad.shape, 3, 3)


def _rotate(matrix: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    return (matrix @ vec.unsqueeze(-1)).squeeze(-1)


def position_v1(pos_ned_m: torch.Tensor, vel_ned_mps: torch.Tensor, quat: torch.Tensor,
                rate_frd_radps: torch.Tensor, sp_pos_ned_m: torch.Tensor, sp_yaw_rad: torch.Tensor,
                sp_vel_ff_ned_mps: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """``position_v1`` for a batch: heading←body matrix (9, row-major), position error and velocity error
    w.r.t. the feed-forward in the heading frame, body rate, then the previous action → ``[N, 18 + A]``.
    A NaN setpoint axis contributes a zero error, as in the numpy builder."""
    to_heading = heading_matrix(sp_yaw_rad).transpose(-1, -2)
    att = to_heading @ quat_to_matrix(quat)
    pos_err = torch.nan_to_num(sp_pos_ned_m - pos_ned_m, nan=0.0)
    vel_err = torch.nan_to_num(sp_vel_ff_ned_mps - vel_ned_mps, nan=0.0)
    return torch.cat((att.flatten(-2), _rotate(to_heading, pos_err), _rotate(to_heading, vel_err),
                      rate_frd_radps, prev_action), dim=-1)


#: the builders training can compute in torch, by the runtime's name
TORCH_BUILDERS: dict[str, Callable[..., torch.Tensor]] = {"position_v1": position_v1}
