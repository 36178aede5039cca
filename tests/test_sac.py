"""DemoSAC's policy: LayerNorm critics, built, trained, saved and loaded through SB3's own paths."""

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from torch import nn

import phirl_gym  # noqa: F401
from phirl_gym.errors import ConfigError
from phirl_gym.sac import DemoSAC, DemoSACPolicy, LayerNormCritic

ENV = "phirl_gym/PointLift-v0"
NORMED = {"net_arch": [32, 16], "critic_layer_norm": True}


def _norms(critic):
    return [[m.normalized_shape[0] for m in q if isinstance(m, nn.LayerNorm)] for q in critic.q_networks]


def test_layer_norm_critics_have_a_norm_after_every_hidden_layer_and_the_actor_none():
    model = DemoSAC("MlpPolicy", ENV, seed=0, policy_kwargs=NORMED)
    assert isinstance(model.policy, DemoSACPolicy)
    for critic in (model.critic, model.critic_target):
        assert isinstance(critic, LayerNormCritic) and _norms(critic) == [[32, 16], [32, 16]]
    assert not any(isinstance(m, nn.LayerNorm) for m in model.actor.modules())
    # the target starts as the critic, and the critic's optimiser holds the normed networks' parameters
    for a, b in zip(model.critic.parameters(), model.critic_target.parameters(), strict=True):
        assert torch.equal(a, b)
    optimised = {id(p) for group in model.critic.optimizer.param_groups for p in group["params"]}
    assert {id(p) for p in model.critic.q_networks[0].parameters()} <= optimised


def test_without_the_flag_the_critic_is_sb3_s():
    model = DemoSAC("MlpPolicy", ENV, seed=0, policy_kwargs={"net_arch": [32, 16]})
    assert type(model.critic) is not LayerNormCritic and _norms(model.critic) == [[], []]


def test_layer_norm_critics_train_and_reload_as_they_were(tmp_path):
    model = DemoSAC("MlpPolicy", ENV, seed=0, learning_starts=50, policy_kwargs=NORMED)
    before = [p.detach().clone() for p in model.critic.parameters()]
    model.learn(150)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.critic.parameters(), strict=True))
    model.save(tmp_path / "policy.zip")
    obs = np.zeros((3, *model.observation_space.shape), np.float32)
    act = np.zeros((3, *model.action_space.shape), np.float32)
    for cls in (DemoSAC, SAC):  # SB3's own SAC.load rebuilds the saved policy class
        loaded = cls.load(tmp_path / "policy.zip", device="cpu")
        assert isinstance(loaded.critic, LayerNormCritic)
        with torch.no_grad():
            q = [torch.cat(m.critic(torch.as_tensor(obs), torch.as_tensor(act)), 1) for m in (model, loaded)]
        torch.testing.assert_close(q[0], q[1])


@pytest.mark.parametrize("flag", ["yes", 1, None])
def test_a_flag_that_is_not_true_or_false_is_refused_by_name(flag):
    with pytest.raises(ConfigError, match=r"policy_kwargs\.critic_layer_norm must be true or false"):
        DemoSAC("MlpPolicy", ENV, seed=0, policy_kwargs={"net_arch": [8], "critic_layer_norm": flag})
