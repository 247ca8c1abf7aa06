"""The seed-002 method, Hwangbo et al. 2017 ("Control of a Quadrotor with Reinforcement Learning"), on the
hover task (:class:`~flightstack.learning.hover_env.HoverEnv`), in plain torch; exported as a policy file.

One iteration:

1. **Main trajectories**: every vehicle flies ``rollout_steps`` policy steps with the current
   *deterministic* policy ``μ_θ(s) = tanh(MLP((o − mean) / std))`` (no noise). Before ``branches``
   randomly drawn steps ``t_k`` the whole batched task is copied (``copy.deepcopy``: vehicle state,
   latency FIFO, random streams), one copy per junction.
2. **Branch trajectories**: from each copy the vehicles take one *exploratory* action
   ``a_f = μ_θ(s) + ε``, ``ε ~ N(0, noise_std² I)``, then fly ``branch_steps − 1`` steps of the
   deterministic policy. The advantage of the perturbation at the junction is the branch's discounted
   return minus the main trajectory's over the same ``branch_steps`` window, each bootstrapped with the
   value function at the window's end: ``A = Σ γʲ r_fʲ + γᴴ V(s_fᴴ) − (Σ γʲ r_pʲ + γᴴ V(s_pᴴ))``. The copy
   carries the random streams, so both legs see the same estimator noise and resets: a paired difference
   that isolates the perturbation.
3. **Value function**: an MLP on the critic observation (ground truth), fitted by regression (Adam,
   mean squared error) to TD(λ) returns of the main trajectories.
4. **Natural-gradient policy step**: with the fixed Gaussian exploration, ``∇ log π(a_f|s) = J_θᵀ ε / σ²``;
   ``g = mean_k Â_k J_kᵀ ε_k / σ²`` (``Â`` the normalised advantages) and the Fisher ``F = mean_k J_kᵀ J_k
   / σ²`` (the Hessian of ``KL = mean ½ |μ_θ − μ_old|² / σ²``). ``F⁻¹ g`` by conjugate gradient on
   Fisher-vector products (double back-propagation of that KL, no Jacobian formed), scaled to the trust
   region ``KL = max_kl``, then a backtracking line search that keeps the step only if the surrogate
   improves and the measured KL stays within ``1.5 · max_kl``.

Paper vs this implementation: Hwangbo et al. fly a deterministic policy, add Gaussian noise at junctions on
the main ("initial") trajectories, fly branch trajectories from there, fit a value network to the values of
the on-policy samples, and take a natural-gradient step under a KL trust region (conjugate gradient on the
Fisher ``Jᵀ Σ⁻¹ J`` of the deterministic policy's Jacobian) on the junction advantages ``r_f + γ v_f − v_p``,
the values taken along the branch and the main trajectory — that is what is done here. What differs, and
why: (a) the branch is restored from an exact copy of the batched task, random streams included, so the
branch and the main leg are a paired comparison over a fixed ``branch_steps`` window (the thesis reset a
single Gazebo model to a saved pose; a simulator copy is cheap here and removes the noise of unrelated
estimator and reset draws); (b) the thesis formed per-junction natural gradients with an SVD pseudo-inverse
of ``Jᵀ D J`` and a fixed learning rate; here one Fisher for the whole batch, solved by conjugate gradient on
Fisher-vector products, with the step length set by the trust region and a line search — the paper's
formulation, and the part the thesis lacked that keeps each step bounded; (c) the advantages are
normalised per iteration and observation normalisation is frozen from the untrained policy's first
flights, so the KL the trust region measures is the policy's true change; (d) the value function sees
ground truth (asymmetric, as the PPO here), and thousands of vehicles fly in one torch batch instead of
one quadrotor in real time; (e) with ``average_last = N`` the exported policy is the mean of the last N
iterates' weights (tail averaging, as stochastic weight averaging does for SGD): each trust-region step
still moves the policy by ``max_kl``, and the mean takes out that step-to-step scatter (on the hover task
its vertical offset, which the runtime's setpoint trim then has less of to remove). The thesis (seed 002)
never converged; ``bench/bench_training.py --compare`` measures this one against PPO.

Determinism: the seed and the config's thread count make the same weights (checked for one and two
threads; ``max_wall_s``, a wall-clock stop for comparisons, gives up that guarantee). A checkpoint ends
every ``reseed_interval`` chunk (actor, critic, the value optimiser, the exploration generator, torch's RNG
state, the curve); since each chunk starts the simulator afresh from its seed, ``resume=True`` continues
from the last one to the same weights, bit for bit.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
from torch import nn

from flightstack.learning.hover_env import SPAN, HoverEnv, HoverTaskConfig, randomisation_from_dict
from flightstack.learning.hover_eval import evaluate_config
from flightstack.learning.learning_curve import plot_learning_curve, save_curve_csv
from flightstack.learning.ppo import chunk_seed, quad_model_from_config
from flightstack.policy.mlp import Mlp
from flightstack.policy.policy_file import load_policy, save_policy

EXPORT_TOLERANCE = 1e-5
OBS_STD_FLOOR = 0.05          # features nearly constant in the first flights (the previous action) stay O(1)


@dataclass(frozen=True)
class HwangboConfig:
    """The ``[hwangbo]`` table."""
    iterations: int = 100
    rollout_steps: int = 32          # main trajectory per vehicle per iteration
    branches: int = 2                # junctions per vehicle per iteration
    branch_steps: int = 16           # window compared at a junction (exploratory step + deterministic ones)
    noise_std: float = 0.1           # exploration noise on the normalised action
    gamma: float = 0.99
    lam: float = 0.95                # TD(λ) value targets
    max_kl: float = 0.01             # trust region; 0 takes no step
    cg_iters: int = 10
    cg_damping: float = 0.01
    line_search_steps: int = 8
    value_epochs: int = 5
    value_mini_batches: int = 4
    value_lr: float = 1e-3
    reseed_interval: int = 10        # fresh staggered episodes every N iterations (as PPO's chunks)
    hidden_dims: tuple[int, ...] = (64, 64)
    activation: str = "elu"
    critic_hidden_dims: tuple[int, ...] = (128, 128)
    output_gain: float = 0.01        # untrained policy ≈ hover command
    max_wall_s: float = 0.0          # > 0: stop after this much training wall time (not deterministic)
    average_last: int = 0            # > 0: export the mean of the actor's weights over the last N iterations

    @classmethod
    def from_dict(cls, d: dict) -> "HwangboConfig":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown [hwangbo] keys {sorted(unknown)}")
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**d)


class Normalised(nn.Module):
    """``net((obs − mean) / std)`` with frozen statistics."""

    def __init__(self, net: nn.Module, mean: torch.Tensor, std: torch.Tensor):
        super().__init__()
        self.net = net
        self.register_buffer("mean", mean.clone())
        self.register_buffer("std", std.clone())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net((obs - self.mean) / self.std)


def lambda_returns(rewards: torch.Tensor, values: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                   trunc_values: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """TD(λ) returns ``[S, N]`` of a window: ``values`` ``[S + 1, N]`` (the last bootstraps the window's
    end), an episode's end cuts the recursion (terminated: 0 after it; truncated: ``trunc_values``, the
    value of its last state). ``lam = 1``: discounted returns bootstrapped at the end."""
    out = torch.empty_like(rewards)
    adv = torch.zeros_like(rewards[0])
    for t in reversed(range(rewards.shape[0])):
        done = terminated[t] | truncated[t]
        next_v = torch.where(terminated[t], 0.0, torch.where(truncated[t], trunc_values[t], values[t + 1]))
        delta = rewards[t] + gamma * next_v - values[t]
        adv = delta + gamma * lam * torch.where(done, 0.0, adv)
        out[t] = adv + values[t]
    return out


def conjugate_gradient(fvp, b: torch.Tensor, iters: int, tol: float = 1e-10) -> torch.Tensor:
    """Solve ``F x = b`` for symmetric positive-definite ``F`` given only ``fvp(v) = F v``."""
    x, r = torch.zeros_like(b), b.clone()
    p, rr = r.clone(), r @ r
    for _ in range(iters):
        fp = fvp(p)
        alpha = rr / (p @ fp)
        x += alpha * p
        r -= alpha * fp
        rr_new = r @ r
        if rr_new < tol:
            break
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def _flat(tensors) -> torch.Tensor:
    return torch.cat([t.reshape(-1) for t in tensors])


def _set_flat(params: list[nn.Parameter], flat: torch.Tensor) -> None:
    i = 0
    with torch.no_grad():
        for p in params:
            p.copy_(flat[i:i + p.numel()].view_as(p))
            i += p.numel()


def rollout(env: HoverEnv, actor: nn.Module, steps: int, first_noise: torch.Tensor | None = None,
            snapshot_at: tuple[int, ...] = ()) -> dict:
    """Fly ``steps`` deterministic policy steps from the env's state (``first_noise`` added to the first
    action); copies of the env taken before the steps in ``snapshot_at``. Returns the window's tensors;
    the ended episodes' last critic observations as rows ``ended_obs`` at (``ended_t``, ``ended_env``)."""
    n = env.num_envs
    critic = torch.empty(steps + 1, n, env.obs["critic"].shape[1])
    policy = torch.empty(steps, n, env.obs["policy"].shape[1])
    rewards, terminated, truncated = (torch.zeros(steps, n), torch.zeros(steps, n, dtype=torch.bool),
                                      torch.zeros(steps, n, dtype=torch.bool))
    ended_t, ended_env, ended_obs = [], [], []
    snapshots, returns = {}, []
    for t in range(steps):
        if t in snapshot_at:
            snapshots[t] = copy.deepcopy(env)
        policy[t], critic[t] = env.obs["policy"], env.obs["critic"]
        with torch.no_grad():
            action = actor(env.obs["policy"])
        if t == 0 and first_noise is not None:
            action = action + first_noise
        _, rewards[t], terminated[t], truncated[t], info = env.step(action)
        if "ended" in info:
            ended_t.append(torch.full_like(info["ended"], t))
            ended_env.append(info["ended"])
            ended_obs.append(info["final_obs"]["critic"])
            returns.append(info["episode_return"])
    critic[steps] = env.obs["critic"]
    empty = torch.zeros(0, dtype=torch.long)
    return {"critic": critic, "policy": policy, "rewards": rewards, "terminated": terminated,
            "truncated": truncated, "snapshots": snapshots,
            "ended_t": torch.cat(ended_t) if ended_t else empty,
            "ended_env": torch.cat(ended_env) if ended_env else empty,
            "ended_obs": torch.cat(ended_obs) if ended_obs else critic.new_zeros(0, critic.shape[2]),
            "episode_returns": torch.cat(returns) if returns else torch.zeros(0)}


def critic_values(critic_net: nn.Module, w: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """The value of every state of a window ``[S + 1, N]`` and of each ended episode's last state, at its
    step and vehicle ``[S, N]`` (0 elsewhere): the critic runs on those rows only."""
    with torch.no_grad():
        values = critic_net(w["critic"]).squeeze(-1)
        ended_values = torch.zeros_like(values[:-1])
        if len(w["ended_t"]):
            ended_values[w["ended_t"], w["ended_env"]] = critic_net(w["ended_obs"]).squeeze(-1)
    return values, ended_values


def window_returns(w: dict, values: torch.Tensor, ended_values: torch.Tensor, start: int, end: int, gamma: float,
                   lam: float) -> torch.Tensor:
    """TD(λ) returns of the window's steps ``start … end − 1``, bootstrapped with the value at ``end``
    (``values``, ``ended_values``: :func:`critic_values` of the window)."""
    return lambda_returns(w["rewards"][start:end], values[start:end + 1], w["terminated"][start:end],
                          w["truncated"][start:end], ended_values[start:end], gamma, lam)


def fit_value(critic_net: nn.Module, optimiser: torch.optim.Optimizer, obs: torch.Tensor, targets: torch.Tensor,
              h: HwangboConfig, generator: torch.Generator) -> float:
    """Regress the value network on (observation, return) pairs; the last epoch's mean loss."""
    n = obs.shape[0]
    size = max(n // h.value_mini_batches, 1)
    loss_sum = 0.0
    for _ in range(h.value_epochs):
        order = torch.randperm(n, generator=generator)
        loss_sum = 0.0
        for i in range(0, n, size):
            idx = order[i:i + size]
            loss = (critic_net(obs[idx]).squeeze(-1) - targets[idx]).square().mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            loss_sum += float(loss.detach()) * len(idx)
    return loss_sum / n


def natural_gradient_step(actor: nn.Module, obs: torch.Tensor, noise: torch.Tensor, adv: torch.Tensor,
                          h: HwangboConfig) -> dict:
    """One trust-region natural-gradient step on the junctions (module docstring, step 4)."""
    params = [p for p in actor.parameters() if p.requires_grad]
    var = h.noise_std ** 2
    with torch.no_grad():
        mu_old = actor(obs)
    a_f = mu_old + noise

    def surrogate() -> torch.Tensor:        # mean Â log π(a_f | s), up to a constant
        return -(adv * (a_f - actor(obs)).square().sum(dim=1)).mean() / (2 * var)

    def kl() -> torch.Tensor:
        return ((actor(obs) - mu_old).square().sum(dim=1)).mean() / (2 * var)

    def fvp(v: torch.Tensor) -> torch.Tensor:
        grads = _flat(torch.autograd.grad(kl(), params, create_graph=True))
        return _flat(torch.autograd.grad(grads @ v, params)) + h.cg_damping * v

    old = _flat(p.detach() for p in params)
    s0 = surrogate()
    g = _flat(torch.autograd.grad(s0, params))
    s0 = float(s0.detach())
    if h.max_kl <= 0 or not torch.isfinite(g).all() or float(g.norm()) == 0.0:
        return {"kl": 0.0, "improvement": 0.0, "accepted": False}
    x = conjugate_gradient(fvp, g, h.cg_iters)
    shs = float(x @ fvp(x))
    if not shs > 0:
        return {"kl": 0.0, "improvement": 0.0, "accepted": False}
    full = math.sqrt(2 * h.max_kl / shs) * x
    for k in range(h.line_search_steps):
        _set_flat(params, old + 0.5 ** k * full)
        with torch.no_grad():
            improvement, measured = float(surrogate()) - s0, float(kl())
        if improvement > 0 and measured <= 1.5 * h.max_kl:
            return {"kl": measured, "improvement": improvement, "accepted": True}
    _set_flat(params, old)
    return {"kl": 0.0, "improvement": 0.0, "accepted": False}


def make_actor(h: HwangboConfig, obs_mean: torch.Tensor, obs_std: torch.Tensor) -> Normalised:
    net = Mlp(obs_mean.numel(), 4, h.hidden_dims, h.activation, "tanh")
    with torch.no_grad():
        last = [m for m in net.layers if isinstance(m, nn.Linear)][-1]
        last.weight.mul_(h.output_gain)
        last.bias.mul_(h.output_gain)
    return Normalised(net, obs_mean, obs_std)


def obs_statistics(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    flat = obs.reshape(-1, obs.shape[-1])
    return flat.mean(dim=0), flat.std(dim=0).clamp(min=OBS_STD_FLOOR)


def export_policy(actor: Normalised, h: HwangboConfig, env: HoverEnv, path: Path, name: str,
                  provenance: dict) -> dict:
    """Write the actor as a ``position..mixer`` policy file (its frozen normaliser is the card's)."""
    card = env.policy_card(name, actor.mean.tolist(), actor.std.tolist(), h.hidden_dims, h.activation, provenance)
    save_policy(path, card, actor.net)
    return card


def _checkpoints(folder: Path) -> list[Path]:
    return sorted(folder.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))


def train_hwangbo(config: dict, out_dir: Path, seed: int, resume: bool = False, progress: bool = True) -> Path:
    """Train a ``position..mixer`` policy by the seed-002 method; writes checkpoints, ``policy.pt``, the
    learning curve (CSV, PNG) and ``summary.json`` in ``out_dir``; returns the policy file's path.
    ``resume``: continue from the last checkpoint there (FileNotFoundError when there is none)."""
    from tqdm import tqdm

    torch.set_num_threads(int(config.get("threads", 1)))
    out_dir = Path(out_dir)
    ckpt_dir = out_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    h = HwangboConfig.from_dict(config.get("hwangbo", {}))
    if not 1 <= h.branch_steps <= h.rollout_steps:
        raise ValueError("[hwangbo] needs 1 <= branch_steps <= rollout_steps")
    if not 0 <= h.average_last <= h.iterations:
        raise ValueError("[hwangbo] needs 0 <= average_last <= iterations")
    model = quad_model_from_config(config)
    env_cfg = HoverTaskConfig.from_dict(config.get("env", {}))
    randomisation = randomisation_from_dict(config.get("randomisation"))
    env = HoverEnv(env_cfg, model, randomisation, seed=chunk_seed(seed, 0))
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    n, obs_size = env.num_envs, env.obs["policy"].shape[1]

    # frozen normalisers from the untrained (≈ hover) policy's first flights
    first = rollout(env, lambda o: torch.zeros(o.shape[0], 4), h.rollout_steps)
    actor = make_actor(h, *obs_statistics(first["policy"]))
    critic_net = Normalised(Mlp(obs_size, 1, h.critic_hidden_dims, h.activation, "none"),
                            *obs_statistics(first["critic"]))
    value_opt = torch.optim.Adam(critic_net.parameters(), lr=h.value_lr)
    actor_params = [p for p in actor.parameters() if p.requires_grad]
    average = {"sum": torch.zeros_like(_flat(p.detach() for p in actor_params), dtype=torch.float64), "count": 0}
    curve: list[dict] = []
    start, wall_before_s = 0, 0.0
    if resume:
        found = _checkpoints(ckpt_dir)
        if not found:
            raise FileNotFoundError(f"--resume: no checkpoint in {ckpt_dir}")
        ckpt = torch.load(found[-1], weights_only=False)
        actor.load_state_dict(ckpt["actor"])
        critic_net.load_state_dict(ckpt["critic"])
        value_opt.load_state_dict(ckpt["value_opt"])
        generator.set_state(ckpt["generator"])
        torch.set_rng_state(ckpt["torch_rng"])
        curve, wall_before_s, initial_score = ckpt["curve"], ckpt["wall_s"], ckpt["initial_score"]
        average = ckpt.get("average", average)
        start = ckpt["iteration"] + 1
    else:
        initial_score = evaluate_config(config, model, randomisation, actor, seed)

    t0 = time.perf_counter()
    bar = tqdm(total=h.iterations, initial=min(start, h.iterations), disable=not progress, unit="it",
               desc=config.get("name", "hwangbo"))
    last_window = h.rollout_steps - h.branch_steps
    for it in range(start, h.iterations):
        if it % h.reseed_interval == 0:
            env.seed(chunk_seed(seed, it), stagger=True)
        junctions = tuple(sorted(torch.randperm(last_window + 1, generator=generator)[:h.branches].tolist()))
        main = rollout(env, actor, h.rollout_steps, snapshot_at=junctions)
        # value function: regression on the main trajectories' TD(λ) returns
        targets = window_returns(main, *critic_values(critic_net, main), 0, h.rollout_steps, h.gamma, h.lam)
        value_loss = fit_value(critic_net, value_opt, main["critic"][:-1].reshape(-1, obs_size),
                               targets.reshape(-1), h, generator)
        # branches: one exploratory action at each junction, paired with the main trajectory's window
        main_values = critic_values(critic_net, main)             # the fitted critic's, shared by the junctions
        obs_k, noise_k, adv_k = [], [], []
        for t in junctions:
            noise = h.noise_std * torch.randn(n, 4, generator=generator)
            branch = rollout(main["snapshots"][t], actor, h.branch_steps, first_noise=noise)
            q_f = window_returns(branch, *critic_values(critic_net, branch), 0, h.branch_steps, h.gamma, 1.0)[0]
            q_p = window_returns(main, *main_values, t, t + h.branch_steps, h.gamma, 1.0)[0]
            obs_k.append(main["policy"][t])
            noise_k.append(noise)
            adv_k.append(q_f - q_p)
        adv = torch.cat(adv_k)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        step = natural_gradient_step(actor, torch.cat(obs_k), torch.cat(noise_k), adv, h)
        if it >= h.iterations - h.average_last:                 # tail averaging of the iterates
            average["sum"] += _flat(p.detach() for p in actor_params)
            average["count"] += 1
        ret = main["episode_returns"]
        curve.append({"iteration": it, "mean_step_reward": float(main["rewards"].mean()),
                      "mean_episode_return": float(ret.mean()) if len(ret) else math.nan, "episodes": len(ret),
                      "value_loss": value_loss, "kl": step["kl"], "surrogate_gain": step["improvement"],
                      "accepted": int(step["accepted"]), "wall_s": wall_before_s + time.perf_counter() - t0})
        bar.update(1)
        bar.set_postfix(reward=f"{curve[-1]['mean_step_reward']:.3f}", kl=f"{step['kl']:.4f}")
        if (it + 1) % h.reseed_interval == 0:            # the end of a chunk: the next one reseeds the sim
            torch.save({"iteration": it, "actor": actor.state_dict(), "critic": critic_net.state_dict(),
                        "value_opt": value_opt.state_dict(), "generator": generator.get_state(),
                        "torch_rng": torch.get_rng_state(), "curve": curve, "wall_s": curve[-1]["wall_s"],
                        "initial_score": initial_score, "average": average}, ckpt_dir / f"model_{it}.pt")
        if h.max_wall_s > 0 and curve[-1]["wall_s"] >= h.max_wall_s:
            break
    bar.close()
    wall_s = wall_before_s + time.perf_counter() - t0
    if average["count"]:
        _set_flat(actor_params, (average["sum"] / average["count"]).to(torch.float32))

    actor.eval()
    score = evaluate_config(config, model, randomisation, actor, seed)
    provenance = {"trainer": "flightstack.learning.hwangbo", "method": "hwangbo",
                  "library": f"torch {torch.__version__}", "config": config, "seed": seed,
                  "iterations": len(curve),
                  "env_steps": len(curve) * n * (h.rollout_steps + h.branches * h.branch_steps),
                  "wall_time_s": round(wall_s, 3), "task_evaluation": score,
                  "task_evaluation_untrained": initial_score, "vehicle_model": asdict(model),
                  "randomisation": asdict(randomisation)}
    provenance = json.loads(json.dumps(provenance))           # plain JSON types only (tuples → lists)
    policy_path = out_dir / "policy.pt"
    export_policy(actor, h, env, policy_path, config.get("name", "hwangbo_hover"), provenance)
    obs = env.obs["policy"]
    with torch.no_grad():
        expected = env.motor_command(actor(obs)).double().numpy()
    loaded = load_policy(policy_path, vehicle="quad", span=SPAN)
    error = float(max(abs(loaded.act(obs.double().numpy()) - expected).max(),
                      abs(loaded.act_torch(obs.double().numpy()) - expected).max()))
    if error > EXPORT_TOLERANCE:
        raise RuntimeError(f"exported policy differs from the trained actor by {error:.3g} (> {EXPORT_TOLERANCE})")
    save_curve_csv(curve, out_dir / "learning_curve.csv")
    plot_learning_curve(curve, out_dir / "learning_curve.png", f"Hwangbo {config.get('name', '')} (seed {seed})")
    (out_dir / "summary.json").write_text(json.dumps(
        {"policy": str(policy_path), "seed": seed, "iterations": len(curve), "wall_time_s": wall_s,
         "export_max_error": error, "task_evaluation": score, "task_evaluation_untrained": initial_score},
        indent=2))
    return policy_path
