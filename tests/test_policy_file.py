"""The policy file format: round trip, and one clear PolicyFileError per way a file can be wrong."""

import numpy as np
import pytest
import torch

from flightstack.policy import PolicyFileError, load_policy, make_card, save_policy
from flightstack.policy.mlp import mlp_from_architecture
from flightstack.policy.policy_file import FORMAT


def _card(**kw):
    return make_card("tiny", "attitude..rate", "torque_thrust", hidden=(8,), **kw)


def _write(path, card=None, **kw):
    card = card or _card(**kw)
    torch.manual_seed(0)
    net = mlp_from_architecture(card["architecture"], card["observation"]["size"], card["action"]["size"])
    save_policy(path, card, net)
    return net


def test_round_trip_gives_the_same_actions(tmp_path):
    card = _card(obs_mean=np.linspace(-1, 1, 12), obs_std=np.linspace(0.5, 2, 12),
                 scale=[0.1, 0.1, 0.05, 0.5], offset=[0, 0, 0, 0.5])
    net = _write(tmp_path / "p.pt", card)
    policy = load_policy(tmp_path / "p.pt", vehicle="quad", span="attitude..rate")
    obs = np.random.default_rng(1).normal(size=12)
    mean, std = np.array(card["obs_mean"]), np.array(card["obs_std"])
    with torch.no_grad():
        raw = net(torch.tensor((obs - mean) / std, dtype=torch.float32)).numpy()
    expected = np.array(card["action"]["offset"]) + np.array(card["action"]["scale"]) * raw
    np.testing.assert_allclose(policy.act(obs), expected, rtol=1e-5, atol=1e-6)
    assert policy.span.replaced == ("attitude", "rate") and policy.rate_hz == 100.0
    assert load_policy(tmp_path / "p.pt", span=("attitude", "rate")).name == "tiny"


def test_missing_file(tmp_path):
    with pytest.raises(PolicyFileError, match="no such file"):
        load_policy(tmp_path / "nope.pt")


def test_truncated_file(tmp_path):
    _write(tmp_path / "p.pt")
    data = (tmp_path / "p.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match="truncated or corrupt"):
        load_policy(tmp_path / "cut.pt")


def test_garbage_and_code_are_not_loaded(tmp_path):
    (tmp_path / "g.pt").write_bytes(b"\x00not a policy" * 50)
    with pytest.raises(PolicyFileError, match="truncated or corrupt"):
        load_policy(tmp_path / "g.pt")
    torch.save({"format": FORMAT, "card": _card(), "state_dict": {}, "x": np.array([1])}, tmp_path / "np.pt")
    with pytest.raises(PolicyFileError, match="corrupt"):   # weights_only refuses arbitrary objects
        load_policy(tmp_path / "np.pt")


def test_wrong_format_tag(tmp_path):
    torch.save({"format": "other/2", "card": {}, "state_dict": {}}, tmp_path / "f.pt")
    with pytest.raises(PolicyFileError, match="format 'other/2' is not"):
        load_policy(tmp_path / "f.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "sd.pt")
    with pytest.raises(PolicyFileError, match="no 'format' tag"):
        load_policy(tmp_path / "sd.pt")


def test_wrong_vehicle_and_span(tmp_path):
    _write(tmp_path / "plane.pt", vehicle="plane")
    with pytest.raises(PolicyFileError, match="made for vehicle 'plane', this vehicle is 'quad'"):
        load_policy(tmp_path / "plane.pt", vehicle="quad")
    _write(tmp_path / "att.pt")
    with pytest.raises(PolicyFileError, match="span is attitude..rate, expected rate..rate"):
        load_policy(tmp_path / "att.pt", span="rate..rate")


def test_card_and_state_dict_mismatch(tmp_path):
    card = _card()
    net = mlp_from_architecture({**card["architecture"], "hidden": [9]}, 12, 4)
    torch.save({"format": FORMAT, "card": card, "state_dict": net.state_dict()}, tmp_path / "m.pt")
    with pytest.raises(PolicyFileError, match="network does not match its card: .*size mismatch"):
        load_policy(tmp_path / "m.pt")


def test_observation_size_mismatch(tmp_path):
    card = _card()
    card["observation"]["size"] = 13
    torch.save({"format": FORMAT, "card": card, "state_dict": {}}, tmp_path / "o.pt")
    with pytest.raises(PolicyFileError, match="observation size 13 does not match builder 'attitude_v1' \\(12"):
        load_policy(tmp_path / "o.pt")
    card = _card()
    card["obs_std"] = card["obs_std"][:-1]
    torch.save({"format": FORMAT, "card": card, "state_dict": {}}, tmp_path / "s.pt")
    with pytest.raises(PolicyFileError, match="obs_std must be a list of 12"):
        load_policy(tmp_path / "s.pt")


def test_span_and_output_must_fit():
    with pytest.raises(ValueError, match="does not fit a span ending at 'mixer'"):
        make_card("x", "position..mixer", "torque_thrust")
    assert make_card("x", "position..rate", "rate_setpoint")["observation"]["size"] == 22
