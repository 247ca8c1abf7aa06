"""``flightstack train`` with the seed-002 method (Hwangbo et al. 2017, flightstack.learning.hwangbo) on the
hover task: a reduced run learns (its deterministic policy scores a stated margin better than the
untrained one on the same seeded episodes), the policy file it writes loads in the runtime and flies as
the trained policy did, and the same seed gives the same weights bit for bit."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import torch

from flightstack.learning.hover_env import HoverEnv, HoverTaskConfig
from flightstack.learning.hover_eval import evaluate_hover
from flightstack.learning.ppo import quad_model_from_config
from flightstack.learning.train import load_config, train
from flightstack.policy.policy_file import load_policy

torch.set_num_threads(1)

CI = Path(__file__).resolve().parents[1] / "models" / "train" / "ci_tiny_hwangbo.toml"
#: 20 iterations, seeds 0, 1, 2 measured: return +76, +53, +56 %, survival 5-11 % -> 81, 50, 62 %
RETURN_GAIN = 1.3
SURVIVAL_GAIN = 0.25


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("hwangbo")
    config = load_config(CI)
    path = train(config, out, seed=0, progress=False)
    return config, out, path


def test_reduced_hwangbo_run_learns(trained):
    config, out, _ = trained
    summary = json.loads((out / "summary.json").read_text())
    before, after = summary["task_evaluation_untrained"], summary["task_evaluation"]
    assert before["mean_return"] > 0
    assert after["mean_return"] >= RETURN_GAIN * before["mean_return"], (before, after)
    assert after["survival"] >= before["survival"] + SURVIVAL_GAIN, (before, after)
    assert (out / "learning_curve.png").stat().st_size > 5000
    assert len((out / "learning_curve.csv").read_text().splitlines()) == 1 + config["hwangbo"]["iterations"]


def test_exported_policy_loads_and_flies_as_trained(trained):
    """The file, as the runtime loads it, flies the seeded evaluation episodes to the trained score."""
    config, out, path = trained
    policy = load_policy(path, vehicle="quad", span="position..mixer")
    card = policy.card
    assert card["observation"]["builder"] == "position_v1" and card["output"] == "motors"
    assert card["provenance"]["method"] == "hwangbo" and card["provenance"]["seed"] == 0
    offset, scale = (torch.tensor(card["action"][k]) for k in ("offset", "scale"))
    e = config["eval"]
    env = HoverEnv(HoverTaskConfig.from_dict({**config["env"], "num_envs": e["num_envs"],
                                              "episode_s": e["episode_s"]}), quad_model_from_config(config))

    def act(obs: torch.Tensor) -> torch.Tensor:    # motor command → the task's normalised action
        return (torch.from_numpy(policy.act(obs.double().numpy())).float() - offset) / scale

    score = evaluate_hover(env, act, seed=10_000, settle_s=e["settle_s"], recover_s=e["recover_s"])
    trained_score = json.loads((out / "summary.json").read_text())["task_evaluation"]
    assert score.survival == pytest.approx(trained_score["survival"], abs=0.02)
    assert score.mean_return == pytest.approx(trained_score["mean_return"], rel=0.01)


def _small(config: dict, **hwangbo) -> dict:
    c = copy.deepcopy(config)
    c["env"].update(num_envs=32)
    c["hwangbo"].update({"iterations": 2, "rollout_steps": 16, "branch_steps": 8, **hwangbo})
    c["eval"].update(num_envs=4)
    return c


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["state_dict"]


def test_same_seed_same_weights(tmp_path):
    config = load_config(CI)
    a = _weights(train(_small(config), tmp_path / "a", seed=3, progress=False))
    b = _weights(train(_small(config), tmp_path / "b", seed=3, progress=False))
    still = _weights(train(_small(config, max_kl=0.0), tmp_path / "c", seed=3, progress=False))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], still[k]) for k in a)          # the policy step moved the weights


def test_resume_continues_to_the_uninterrupted_weights(tmp_path):
    """A run cut after 2 of 3 chunks and resumed from its checkpoint ends with the weights of the run that
    was never cut, bit for bit, and one learning curve."""
    config = load_config(CI)
    whole = _weights(train(_small(config, iterations=3, reseed_interval=1), tmp_path / "whole", seed=3,
                           progress=False))
    train(_small(config, iterations=2, reseed_interval=1), tmp_path / "cut", seed=3, progress=False)
    resumed = _weights(train(_small(config, iterations=3, reseed_interval=1), tmp_path / "cut", seed=3,
                             resume=True, progress=False))
    assert whole.keys() == resumed.keys() and all(torch.equal(whole[k], resumed[k]) for k in whole)
    curve = (tmp_path / "cut" / "learning_curve.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in curve[1:]] == ["0", "1", "2"]
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(_small(config), tmp_path / "empty", seed=3, resume=True, progress=False)


def test_shipped_seed002_policy_flies_the_full_sitl_on_the_estimate():
    """``models/policies/position_mixer_hwangbo.pt`` (the seed-002 method, seed 0) from take-off: a 10 m
    GUIDED hover on the estimate and, flown on truth, within the issue's 0.01 m over the suite's 10-s hold
    (its card: 0.032 m and 0.0087 m on the full suite)."""
    from sitl.eval_scenarios import ControllerSpec, hover
    from sitl.evaluate import FULL
    spec = ControllerSpec("policy", "models/policies/position_mixer_hwangbo.pt")
    on_estimate = hover(spec, seed=1, hold_s=FULL.hover_s, settle_s=FULL.settle_s)
    on_truth = hover(spec, seed=1, hold_s=FULL.hover_s, settle_s=FULL.settle_s, state_source="truth")
    assert on_estimate["flew"] and on_truth["flew"]
    assert on_estimate["rms_est_m"] < 0.06 and on_truth["rms_truth_m"] < 0.01
    card = load_policy("models/policies/position_mixer_hwangbo.pt").card
    assert card["provenance"]["method"] == "hwangbo" and card["span"] == ["position", "mixer"]


def test_tail_average_is_the_mean_of_the_last_iterates_and_survives_a_resume(tmp_path):
    """``average_last = 2`` of 3 iterations exports the mean of the actor after iterations 1 and 2 (the
    checkpoints hold each iterate); a run whose last checkpoint is lost resumes to the same average."""
    import shutil
    config = load_config(CI)
    small = _small(config, iterations=3, reseed_interval=1, average_last=2)
    averaged = _weights(train(small, tmp_path / "avg", seed=3, progress=False))
    iterates = [torch.load(tmp_path / "avg" / "checkpoints" / f"model_{i}.pt", weights_only=False)["actor"]
                for i in (1, 2)]
    for k, v in averaged.items():
        mean = (iterates[0][f"net.{k}"].double() + iterates[1][f"net.{k}"].double()) / 2
        assert torch.allclose(v.double(), mean, rtol=0, atol=1e-7), k
        assert not torch.equal(v, iterates[1][f"net.{k}"])                 # not the last iterate
    shutil.copytree(tmp_path / "avg", tmp_path / "cut")
    (tmp_path / "cut" / "checkpoints" / "model_2.pt").unlink()
    resumed = _weights(train(small, tmp_path / "cut", seed=3, resume=True, progress=False))
    assert all(torch.equal(averaged[k], resumed[k]) for k in averaged)
    with pytest.raises(ValueError, match="average_last"):
        train(_small(config, iterations=2, average_last=3), tmp_path / "bad", seed=3, progress=False)
