"""``flightstack train`` with PPO (rsl-rl-lib) on the hover task: a reduced run learns (its deterministic
policy scores a stated margin better than the untrained one on the same seeded episodes), the policy file
it writes loads in the runtime and flies exactly the trained actor, the same seed gives the same policy
bit for bit, and ``--resume`` continues to that same policy."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import pytest
import torch

from flightstack.cli import main as cli_main
from flightstack.learning.hover_env import HoverEnv, HoverTaskConfig
from flightstack.learning.ppo import quad_model_from_config
from flightstack.learning.train import load_config, train
from flightstack.policy.policy_file import load_policy

torch.set_num_threads(1)

CONFIGS = Path(__file__).resolve().parents[1] / "models" / "train"
CI = CONFIGS / "ci_tiny.toml"
#: the reduced run's deterministic policy must return this much more than the untrained one
RETURN_GAIN = 1.3


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    config = load_config(CI)
    path = train(config, out, seed=0, progress=False)
    return config, out, path


def test_reduced_ppo_run_learns(trained):
    config, out, _ = trained
    summary = json.loads((out / "summary.json").read_text())
    before, after = summary["task_evaluation_untrained"], summary["task_evaluation"]
    assert before["mean_return"] > 0
    assert after["mean_return"] >= RETURN_GAIN * before["mean_return"], (before, after)
    assert after["survival"] >= before["survival"] + 0.25
    assert (out / "learning_curve.png").stat().st_size > 5000
    assert len((out / "learning_curve.csv").read_text().splitlines()) == 1 + config["ppo"]["iterations"]
    n, every = config["ppo"]["iterations"], config["ppo"]["save_interval"]
    assert sorted(p.name for p in (out / "checkpoints").glob("*.pt")) == sorted(
        f"model_{i}.pt" for i in range(every - 1, n, every))


def _actor_by_hand(state: dict, obs: torch.Tensor) -> torch.Tensor:
    """rsl-rl's MLPModel forward from its checkpointed state dict, written out: normaliser, ELU MLP."""
    x = (obs - state["obs_normalizer._mean"]) / (state["obs_normalizer._std"] + 1e-2)
    linears = sorted({int(k.split(".")[1]) for k in state if k.startswith("mlp.")})
    for i, k in enumerate(linears):
        x = torch.nn.functional.linear(x, state[f"mlp.{k}.weight"], state[f"mlp.{k}.bias"])
        if i < len(linears) - 1:
            x = torch.nn.functional.elu(x)
    return x


def test_exported_policy_loads_and_flies_the_trained_actor(trained):
    config, out, path = trained
    policy = load_policy(path, vehicle="quad", span="position..mixer")
    card = policy.card
    assert card["observation"]["builder"] == "position_v1" and card["output"] == "motors"
    assert card["rate_hz"] == 100.0 and card["architecture"]["output_activation"] == "tanh"
    prov = card["provenance"]
    assert prov["method"] == "ppo" and prov["seed"] == 0 and prov["iterations"] == config["ppo"]["iterations"]
    assert prov["wall_time_s"] > 0 and prov["config"]["name"] == "ci_tiny"
    assert prov["library"].startswith("rsl-rl-lib")
    model = quad_model_from_config(config)
    assert card["action"]["offset"] == pytest.approx([model.hover_command] * 4)

    last = config["ppo"]["iterations"] - 1
    state = torch.load(out / "checkpoints" / f"model_{last}.pt", weights_only=False)["actor_state_dict"]
    env = HoverEnv(HoverTaskConfig.from_dict({**config["env"], "num_envs": 128}), model, seed=7)
    obs = [env.obs["policy"]]
    for _ in range(30):
        obs.append(env.step(torch.rand(128, 4) * 0.2 - 0.1)[0]["policy"])
    obs = torch.cat(obs)
    expected = model.hover_command + (1 - model.hover_command) * torch.tanh(_actor_by_hand(state, obs))
    for act in (policy.act, policy.act_torch):      # the runtime's numpy twin and the torch module
        assert abs(act(obs.double().numpy()) - expected.double().numpy()).max() <= 1e-5


def _small(config: dict, iterations: int) -> dict:
    c = copy.deepcopy(config)
    c["env"].update(num_envs=32)
    c["ppo"].update(iterations=iterations, save_interval=1)
    c["eval"].update(num_envs=4)
    return c


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["state_dict"]


def test_same_seed_same_policy_and_resume_continues_to_it(tmp_path):
    """Two runs of one seed, the second cut after 2 of 3 iterations and resumed: the same weights, bit
    for bit (so the same seed gives the same policy, and a resumed run the uninterrupted one's)."""
    config = load_config(CI)
    whole = train(_small(config, 3), tmp_path / "whole", seed=3, progress=False)
    train(_small(config, 2), tmp_path / "cut", seed=3, progress=False)
    resumed = train(_small(config, 3), tmp_path / "cut", seed=3, resume=True, progress=False)
    w, r = _weights(whole), _weights(resumed)
    assert w.keys() == r.keys() and all(torch.equal(w[k], r[k]) for k in w)
    first = torch.load(tmp_path / "whole" / "checkpoints" / "model_0.pt", weights_only=False)["actor_state_dict"]
    assert not torch.equal(first["mlp.0.weight"], w["layers.0.weight"])                  # it did train
    curve = (tmp_path / "cut" / "learning_curve.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in curve[1:]] == ["0", "1", "2"]


def _cli(*argv: str) -> int:
    """``flightstack train ARGV`` in this process."""
    return cli_main(["train", *argv])


def test_train_cli_refuses_bad_input(tmp_path, capsys):
    assert _cli(str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('method = "dqn"\n')
    assert _cli(str(bad), "--out", str(tmp_path / "o")) == 2
    bad.write_text("method = [\n")
    assert _cli(str(bad), "--out", str(tmp_path / "o")) == 2
    assert _cli(str(CI), "--out", str(tmp_path / "empty"), "--resume") == 2
    err = capsys.readouterr().err
    assert "no such file" in err.lower() or "cannot read" in err
    assert "method must be one of" in err and "not valid TOML" in err and "no checkpoint" in err
    assert "Traceback" not in err


def test_config_vehicle_is_the_mujoco_hummingbird():
    from sitl.quad_mujoco import QuadMujoco
    truth = dataclasses.asdict(QuadMujoco().params.quad_model())
    for name in ("ci_tiny.toml", "hover_position_mixer.toml"):
        model = dataclasses.asdict(quad_model_from_config(load_config(CONFIGS / name)))
        for key, value in truth.items():
            assert model[key] == pytest.approx(value, rel=1e-6), (name, key)
