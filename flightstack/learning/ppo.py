"""PPO on the hover task with rsl-rl-lib (ETH's batched-torch PPO), and export of the trained actor to a
flightstack policy file.

* :class:`RslHoverEnv` adapts :class:`~flightstack.learning.hover_env.HoverEnv` to rsl-rl's ``VecEnv``:
  observation groups ``policy`` (from the estimate: the actor's) and ``critic`` (from truth), ``dones =
  terminated | truncated`` with ``time_outs`` for the bootstrap. The actor's Gaussian samples pass through
  ``tanh`` into the task's normalised action ``[-1, 1]``, so the deterministic policy is
  ``tanh(mean)``: exactly an :class:`~flightstack.policy.mlp.Mlp` with a ``tanh`` output.
* :func:`train_ppo` runs rsl-rl's ``OnPolicyRunner`` in chunks of ``save_interval`` iterations; each
  chunk starts the vehicles afresh from a seed derived from (seed, iteration), their episode clocks
  staggered so that resets spread over the episode length, and ends with a checkpoint
  (actor, critic, optimiser, normalisers, torch's RNG state, the curve), so ``resume=True`` continues from
  the last one and gives bit for bit the policy an uninterrupted run gives. The actor's last layer
  starts scaled by ``output_gain`` (0.01): the untrained policy commands about the hover command.
  ``summary.json`` (and the card) hold the deterministic policy's task score
  (:mod:`~flightstack.learning.hover_eval`, still air) before and after training.
* :func:`export_actor` writes the actor as a ``position..mixer`` policy file: the MLP's weights, the
  actor's empirical normaliser as ``obs_mean`` / ``obs_std`` (rsl-rl divides by ``std + eps``, so
  ``obs_std = std + eps``), the task's action scale and offset, and the provenance.

Determinism: one torch thread (``torch.set_num_threads(1)``, set here) and the seed make the same
state dict on the same machine and torch build; more threads may reorder float sums.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import time
from dataclasses import asdict
from importlib.metadata import version
from pathlib import Path

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from flightstack.learning.hover_env import SPAN, HoverEnv, HoverTaskConfig, randomisation_from_dict
from flightstack.learning.hover_eval import evaluate_config
from flightstack.learning.learning_curve import plot_learning_curve, save_curve_csv
from flightstack.learning.quad_model import QuadModel
from flightstack.policy.mlp import Mlp
from flightstack.policy.policy_file import load_policy, save_policy

#: rsl-rl's settings unless the config's [ppo] tables say otherwise
DEFAULT_ALGORITHM = {"class_name": "PPO", "num_learning_epochs": 5, "num_mini_batches": 4, "clip_param": 0.2,
                     "gamma": 0.99, "lam": 0.95, "value_loss_coef": 1.0, "entropy_coef": 0.005,
                     "learning_rate": 1e-3, "max_grad_norm": 1.0, "schedule": "adaptive", "desired_kl": 0.01}
DEFAULT_ACTOR = {"hidden_dims": [64, 64], "activation": "elu", "init_std": 0.1, "output_gain": 0.01}
DEFAULT_CRITIC = {"hidden_dims": [128, 128], "activation": "elu"}
EXPORT_TOLERANCE = 1e-5


class RslHoverEnv(VecEnv):
    """:class:`HoverEnv` as rsl-rl's ``VecEnv``; also totals the rewards and episode returns of each
    iteration for the learning curve (:meth:`drain_stats`)."""

    def __init__(self, env: HoverEnv):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = 4
        self.max_episode_length = env.max_episode_steps
        self.device = "cpu"
        self.cfg = asdict(env.cfg)
        self._reward_sum, self._reward_count, self._returns = 0.0, 0, []

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf = value

    def get_observations(self) -> TensorDict:
        return TensorDict(self.env.obs, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor):
        obs, reward, terminated, truncated, info = self.env.step(torch.tanh(actions))
        self._reward_sum += float(reward.sum())
        self._reward_count += reward.numel()
        if "episode_return" in info:
            self._returns.append(info["episode_return"])
        return (TensorDict(obs, batch_size=[self.num_envs]), reward, terminated | truncated,
                {"time_outs": truncated})

    def drain_stats(self) -> tuple[float, float, int]:
        """(mean reward per step, mean return of the episodes ended, their number) since the last call."""
        returns = torch.cat(self._returns) if self._returns else torch.zeros(0)
        step = self._reward_sum / max(self._reward_count, 1)
        self._reward_sum, self._reward_count, self._returns = 0.0, 0, []
        return step, float(returns.mean()) if len(returns) else math.nan, len(returns)


def rsl_config(ppo: dict) -> dict:
    """rsl-rl's ``train_cfg`` from the config's ``[ppo]`` table."""
    actor = {**DEFAULT_ACTOR, **ppo.get("actor", {})}
    actor.pop("output_gain")
    critic = {**DEFAULT_CRITIC, **ppo.get("critic", {})}
    return {
        "num_steps_per_env": int(ppo.get("num_steps_per_env", 24)),
        "save_interval": int(ppo.get("save_interval", 50)),
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "check_for_nan": True,
        "algorithm": {**DEFAULT_ALGORITHM, **ppo.get("algorithm", {})},
        "actor": {"class_name": "MLPModel", "hidden_dims": list(actor["hidden_dims"]),
                  "activation": actor["activation"], "obs_normalization": True,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": float(actor["init_std"]),
                                       "std_type": "scalar"}},
        "critic": {"class_name": "MLPModel", "hidden_dims": list(critic["hidden_dims"]),
                   "activation": critic["activation"], "obs_normalization": True},
    }


def quad_model_from_config(config: dict) -> QuadModel:
    """The vehicle the task simulates: ``model_file`` (a QuadModel JSON, e.g. from system identification)
    or an inline ``[model]`` table of QuadModel fields."""
    if "model_file" in config:
        return QuadModel.load(config["model_file"])
    if "model" not in config:
        raise ValueError("config needs a [model] table or a model_file")
    return QuadModel.from_dict(config["model"])


def _score(config: dict, model: QuadModel, randomisation, actor, seed: int) -> dict:
    """The deterministic policy on the config's seeded evaluation task."""
    return evaluate_config(config, model, randomisation, lambda obs: deterministic_action(actor, obs), seed)


def chunk_seed(seed: int, iteration: int) -> int:
    """Seed of the vehicles' episodes for the chunk of training starting at ``iteration``."""
    return int(np.random.SeedSequence([seed, iteration]).generate_state(1)[0])


def deterministic_action(actor, obs_policy: torch.Tensor) -> torch.Tensor:
    """The actor's deterministic normalised action in [-1, 1] for raw policy observations."""
    with torch.inference_mode():
        return torch.tanh(actor(TensorDict({"policy": obs_policy}, batch_size=[obs_policy.shape[0]])))


def export_actor(actor, actor_cfg: dict, env: HoverEnv, path: Path, name: str, provenance: dict) -> dict:
    """Write the rsl-rl actor as a policy file (see the module docstring); returns its card."""
    normaliser = actor.obs_normalizer
    mean = normaliser._mean.squeeze(0)
    std = normaliser._std.squeeze(0) + normaliser.eps
    card = env.policy_card(name, mean.tolist(), std.tolist(), actor_cfg["hidden_dims"], actor_cfg["activation"],
                           provenance)
    net = Mlp(card["observation"]["size"], card["action"]["size"], card["architecture"]["hidden"],
              card["architecture"]["activation"], "tanh")
    net.layers.load_state_dict(actor.mlp.state_dict())     # same nn.Sequential numbering: Linear, act, …
    save_policy(path, card, net)
    return card


def exported_action_error(path: Path, actor, env: HoverEnv, obs_policy: torch.Tensor) -> float:
    """Largest difference (motor command) between the policy file, as the runtime loads and runs it
    (torch and its numpy twin), and the rsl-rl actor's deterministic output, on ``obs_policy``."""
    policy = load_policy(path, vehicle="quad", span=SPAN)
    expected = env.motor_command(deterministic_action(actor, obs_policy)).double().numpy()
    obs = obs_policy.double().numpy()
    errors = [np.abs(policy.act_torch(obs) - expected).max(), np.abs(policy.act(obs) - expected).max()]
    return float(max(errors))


def _checkpoints(folder: Path) -> list[Path]:
    return sorted(folder.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))


def train_ppo(config: dict, out_dir: Path, seed: int, resume: bool = False, progress: bool = True) -> Path:
    """Train a ``position..mixer`` policy by PPO as ``config`` says; writes checkpoints, the learning curve
    (CSV, PNG), ``summary.json`` and ``policy.pt`` in ``out_dir``; returns the policy file's path."""
    from tqdm import tqdm

    torch.set_num_threads(int(config.get("threads", 1)))
    out_dir = Path(out_dir)
    ckpt_dir = out_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    ppo = config.get("ppo", {})
    iterations = int(ppo.get("iterations", 100))
    train_cfg = rsl_config(ppo)
    save_interval = train_cfg["save_interval"]
    model = quad_model_from_config(config)
    env_cfg = HoverTaskConfig.from_dict(config.get("env", {}))
    randomisation = randomisation_from_dict(config.get("randomisation"))
    env = HoverEnv(env_cfg, model, randomisation, seed=chunk_seed(seed, 0))
    vec = RslHoverEnv(env)
    torch.manual_seed(seed)
    with contextlib.redirect_stdout(io.StringIO()):        # rsl-rl prints the models' layout
        runner = OnPolicyRunner(vec, train_cfg, log_dir=None, device="cpu")
    # The actor's last layer starts scaled down, so the untrained policy commands ≈ hover (a = 0) rather
    # than a random constant tilt that flips every vehicle in its first second.
    gain = float({**DEFAULT_ACTOR, **ppo.get("actor", {})}["output_gain"])
    with torch.no_grad():
        last = runner.alg.get_policy().mlp.output_layer
        last.weight.mul_(gain)
        last.bias.mul_(gain)

    curve: list[dict] = []
    wall_before_s, start = 0.0, 0
    if resume:
        found = _checkpoints(ckpt_dir)
        if not found:
            raise FileNotFoundError(f"--resume: no checkpoint in {ckpt_dir}")
        infos = runner.load(str(found[-1]))
        curve, wall_before_s = infos["curve"], infos["wall_s"]
        torch.set_rng_state(infos["torch_rng"])
        start = runner.current_learning_iteration + 1
    t0 = time.perf_counter()

    bar = tqdm(total=iterations, initial=min(start, iterations), disable=not progress, unit="it",
               desc=config.get("name", "ppo"))

    def on_iteration(_runner, it: int, loss: dict, stats: dict) -> None:
        step_reward, ep_return, episodes = vec.drain_stats()
        curve.append({"iteration": it, "mean_step_reward": step_reward, "mean_episode_return": ep_return,
                      "episodes": episodes, "value_loss": loss["value"], "surrogate_loss": loss["surrogate"],
                      "policy_std": stats["Model/mean_policy_std"],
                      "learning_rate": stats["Optimizer/learning_rate"],
                      "wall_s": wall_before_s + time.perf_counter() - t0})
        bar.update(1)
        bar.set_postfix(reward=f"{step_reward:.3f}", ret=f"{ep_return:.1f}")

    runner.iteration_callbacks.append(on_iteration)
    if start == 0:
        initial_score = _score(config, model, randomisation, runner.alg.get_policy(), seed)
    else:
        initial_score = infos["initial_score"]
    it = start
    while it < iterations:
        n = min(save_interval - it % save_interval, iterations - it)
        env.seed(chunk_seed(seed, it), stagger=True)
        runner.learn(n)
        it += n
        runner.save(str(ckpt_dir / f"model_{it - 1}.pt"),
                    infos={"curve": curve, "wall_s": wall_before_s + time.perf_counter() - t0,
                           "torch_rng": torch.get_rng_state(), "initial_score": initial_score})
    bar.close()
    wall_s = wall_before_s + time.perf_counter() - t0

    actor = runner.alg.get_policy().eval()
    score = _score(config, model, randomisation, actor, seed)
    provenance = {"trainer": "flightstack.learning.ppo", "method": "ppo",
                  "library": f"rsl-rl-lib {version('rsl-rl-lib')}", "torch": torch.__version__, "config": config, "seed": seed, "iterations": iterations,
                  "env_steps": iterations * train_cfg["num_steps_per_env"] * env.num_envs,
                  "wall_time_s": round(wall_s, 3), "task_evaluation": score,
                  "task_evaluation_untrained": initial_score, "vehicle_model": asdict(model),
                  "randomisation": asdict(randomisation)}
    provenance = json.loads(json.dumps(provenance))           # plain JSON types only (tuples → lists)
    policy_path = out_dir / "policy.pt"
    export_actor(actor, train_cfg["actor"], env, policy_path, config.get("name", "ppo_hover"), provenance)
    error = exported_action_error(policy_path, actor, env, env.obs["policy"])
    if error > EXPORT_TOLERANCE:
        raise RuntimeError(f"exported policy differs from the trained actor by {error:.3g} (> {EXPORT_TOLERANCE})")
    save_curve_csv(curve, out_dir / "learning_curve.csv")
    plot_learning_curve(curve, out_dir / "learning_curve.png", f"PPO {config.get('name', '')} (seed {seed})")
    (out_dir / "summary.json").write_text(json.dumps(
        {"policy": str(policy_path), "seed": seed, "iterations": iterations, "wall_time_s": wall_s,
         "export_max_error": error, "task_evaluation": score,
         "task_evaluation_untrained": initial_score}, indent=2))
    return policy_path
