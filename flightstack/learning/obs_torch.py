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

from flightstack.learning.batched_quad import rotation_rows


def _to_heading(c: torch.Tensor, s: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Component-major NED vectors / matrix columns ``[3, N]`` → the heading frame (a turn by −yaw about
    down, given as its cos and sin)."""
    return torch.stack((c * v[0] + s * v[1], c * v[1] - s * v[0], v[2]))


def position_v1(pos_ned_m: torch.Tensor, vel_ned_mps: torch.Tensor, quat: torch.Tensor,
                rate_frd_radps: torch.Tensor, sp_pos_ned_m: torch.Tensor, sp_yaw_rad: torch.Tensor,
                sp_vel_ff_ned_mps: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """``position_v1`` for a batch: heading←body matrix (9, row-major), position error and velocity error
    w.r.t. the feed-forward in the heading frame, body rate, then the previous action → ``[N, 18 + A]``.
    A NaN setpoint axis contributes a zero error, as in the numpy builder. Computed component-major
    (``[k, N]``), where CPU torch is fastest."""
    c, s = torch.cos(sp_yaw_rad), torch.sin(sp_yaw_rad)
    rot = rotation_rows(quat.T).view(3, 3, -1)                          # [row, column, N]
    att = torch.stack((c * rot[0] + s * rot[1], c * rot[1] - s * rot[0], rot[2])).view(9, -1)
    pos_err = torch.nan_to_num(sp_pos_ned_m - pos_ned_m, nan=0.0).T
    vel_err = torch.nan_to_num(sp_vel_ff_ned_mps - vel_ned_mps, nan=0.0).T
    return torch.cat((att, _to_heading(c, s, pos_err), _to_heading(c, s, vel_err), rate_frd_radps.T,
                      prev_action.T)).T.contiguous()


#: the builders training can compute in torch, by the runtime's name
TORCH_BUILDERS: dict[str, Callable[..., torch.Tensor]] = {"position_v1": position_v1}
