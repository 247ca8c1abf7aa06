"""The hover task as a gymnasium ``VectorEnv`` (gymnasium 1.x API), for Stable-Baselines3, skrl or torchrl.

A thin numpy face on :class:`~flightstack.learning.hover_env.HoverEnv` (which stays torch and batched):
``single_observation_space`` is the ``position_v1`` observation (22 float32, raw, from the estimate),
``single_action_space`` the normalised motor command ``[-1, 1]⁴`` (``u = offset + scale · a``, both in
:attr:`HoverVectorEnv.action_offset` / ``action_scale`` and in a trained policy's card). Ended
sub-environments reset in the same step (``AutoresetMode.SAME_STEP``): the returned observation is the
new episode's, the ended one's last is in ``info["final_obs"]`` (masked by ``info["_final_obs"]``).
``reset(seed=N)`` restarts every vehicle from seed N; the same seed and actions give the same
trajectory.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from flightstack.learning.hover_env import ACTION_SIZE, OBS_SIZE, HoverEnv, HoverTaskConfig
from flightstack.learning.quad_model import QuadModel
from flightstack.learning.randomisation import Randomisation


class HoverVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, model: QuadModel, cfg: HoverTaskConfig = HoverTaskConfig(),
                 randomisation: Randomisation | None = None, seed: int = 0):
        self.task = HoverEnv(cfg, model, randomisation, seed=seed)
        self.num_envs = cfg.num_envs
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.action_offset = self.task.action_offset.numpy().copy()
        self.action_scale = self.task.action_scale.numpy().copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.task.seed(seed)
        else:
            self.task.reset_envs(torch.arange(self.num_envs))
            self.task.obs = self.task.observe()
        return self.task.obs["policy"].numpy().copy(), {}

    def step(self, actions):
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32).reshape(self.num_envs, ACTION_SIZE))
        obs, reward, terminated, truncated, extra = self.task.step(a)
        info: dict = {}
        if "ended" in extra:
            ended = extra["ended"].numpy()
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[ended] = True
            final_obs = np.full(self.num_envs, None, dtype=object)
            for row, k in zip(extra["final_obs"]["policy"].numpy(), ended):
                final_obs[k] = row.copy()
            episode_return = np.zeros(self.num_envs)
            episode_return[ended] = extra["episode_return"].numpy()
            info = {"final_obs": final_obs, "_final_obs": mask,
                    "episode_return": episode_return, "_episode_return": mask}
        return (obs["policy"].numpy().copy(), reward.numpy().astype(np.float64), terminated.numpy().copy(),
                truncated.numpy().copy(), info)
