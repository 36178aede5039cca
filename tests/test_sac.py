"""DemoSAC's policy and gradient steps: LayerNorm critics, an ensemble's subset, the clone's proposals."""

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.utils import set_random_seed
from torch import nn

import phirl_gym  # noqa: F401
from phirl_gym.bc import clone
from phirl_gym.errors import ConfigError
from phirl_gym.expert import ExpertData
from phirl_gym.sac import DemoSAC
from phirl_gym.sac_policy import DemoSACPolicy, LayerNormCritic
from phirl_gym.sac_update import Changes, _actor_loss, _next_value, train_steps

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


def _params(model):
    return [p.detach().clone() for p in model.policy.parameters()]


def test_the_written_out_gradient_steps_are_sb3_s_to_the_last_bit():
    models = []
    for _ in range(2):  # each built and trained in turn: both seed torch's global RNG when built
        models.append(
            DemoSAC("MlpPolicy", ENV, seed=0, learning_starts=50, policy_kwargs={"net_arch": [32, 32]})
        )
        models[-1].learn(100)
    updates = (lambda m: SAC.train(m, 60, 64), lambda m: train_steps(m, 60, 64, Changes()))
    for model, update in zip(models, updates, strict=True):
        set_random_seed(1)  # the same draws for both: batches (numpy) and actions (torch)
        before = _params(model)
        update(model)
        assert model._n_updates == 110 and any(
            not torch.equal(a, b) for a, b in zip(before, _params(model), strict=True)
        )
    for a, b in zip(*(_params(m) for m in models), strict=True):
        assert torch.equal(a, b)


def _constant_critics(critic, values):
    """Make ``critic`` value every action at ``values`` (one per Q-network), for every state."""
    critic.forward = lambda obs, actions: tuple(torch.full((len(obs), 1), v) for v in values)


def test_the_target_is_the_minimum_over_a_fresh_random_subset_and_the_actor_follows_the_mean():
    kwargs = {"net_arch": [8], "n_critics": 5}
    model = DemoSAC("MlpPolicy", ENV, seed=0, critic_subset=2, policy_kwargs=kwargs)
    _constant_critics(model.critic_target, [1.0, 2.0, 3.0, 4.0, 5.0])
    obs = torch.zeros((1, *model.observation_space.shape))
    zero = torch.tensor(0.0)
    values = {_next_value(model, model._changes(), obs, zero).item() for _ in range(200)}
    assert values == {1.0, 2.0, 3.0, 4.0}  # the minimum of two of five, never the largest
    assert {_next_value(model, Changes(critic_subset=5), obs, zero).item() for _ in range(20)} == {1.0}
    _constant_critics(model.critic, [1.0, 2.0, 3.0, 4.0, 5.0])
    actions, log_prob = torch.zeros((1, 4)), torch.zeros((1, 1))
    assert _actor_loss(model, model._changes(), obs, actions, log_prob, zero).item() == -3.0
    assert _actor_loss(model, Changes(), obs, actions, log_prob, zero).item() == -1.0


def test_with_an_ensemble_s_subset_the_clone_s_action_is_valued_by_the_same_subset():
    model = DemoSAC(
        "MlpPolicy", ENV, seed=0, critic_subset=2, policy_kwargs={"net_arch": [8], "n_critics": 5}
    )
    marker = 0.99  # the clone's action; the actor's sampled ones are never exactly this

    def clone_actor(obs, deterministic=True):
        return torch.full((len(obs), 4), marker)

    def values(obs, actions):  # each Q-network values the clone's action 0.5 above the actor's
        offset = 0.5 if bool(torch.all(actions == marker)) else 0.0
        return tuple(torch.full((len(obs), 1), v + offset) for v in (1.0, 2.0, 3.0, 4.0, 5.0))

    model.critic_target.forward = values
    obs, zero = torch.zeros((1, *model.observation_space.shape)), torch.tensor(0.0)
    changes = Changes(critic_subset=2, clone_actor=clone_actor)
    seen = {_next_value(model, changes, obs, zero).item() for _ in range(200)}
    assert seen == {1.5, 2.5, 3.5, 4.5}  # the clone's minimum over the actor's subset, never over all five


@pytest.mark.parametrize("subset", [0, 3, True, 1.5])
def test_a_subset_the_ensemble_cannot_give_is_refused_by_name(subset):
    with pytest.raises(
        ConfigError, match=r"algo_kwargs\.critic_subset must be a whole number from 1 to .*\(2\)"
    ):
        DemoSAC("MlpPolicy", ENV, seed=0, critic_subset=subset, policy_kwargs={"net_arch": [8]})


def _linear_demos(n=200):
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (n, 11)).astype(np.float32)
    return ExpertData(obs, np.tanh(obs[:, :4] - obs[:, 4:8]), obs, np.zeros(n))


def _cloned_chooser(**kwargs):
    model = DemoSAC(
        "MlpPolicy",
        ENV,
        seed=0,
        learning_starts=50,
        policy_kwargs={"net_arch": [32], "clone_choice": True},
        **kwargs,
    )
    clone(model, _linear_demos(), steps=300, seed=0)
    return model


def _critic_preferring(critic, target):
    """Make ``critic`` value an action by its closeness to ``target(obs)``."""
    critic.forward = lambda obs, actions: (-((actions - target(obs)) ** 2).sum(1, keepdim=True),) * 2


def test_the_clone_proposes_and_the_critic_picks_when_acting_and_in_the_target():
    model = _cloned_chooser()
    policy = model.policy
    for a, b in zip(policy.actor.parameters(), policy.clone_actor.parameters(), strict=True):
        assert torch.equal(a, b) and not b.requires_grad
    with torch.no_grad():  # the actor moves away from the clone
        for p in policy.actor.parameters():
            p.add_(0.3)
    obs = torch.as_tensor(_linear_demos(8).obs)
    cloned = policy.clone_actor(obs, deterministic=True).detach()
    mine = policy.actor(obs, deterministic=True).detach()
    for target, expected in ((lambda o: cloned, cloned), (lambda o: mine, mine)):
        _critic_preferring(policy.critic, target)
        torch.testing.assert_close(policy._predict(obs, deterministic=True), expected)
    # the target: the clone's value wins where it is above the actor's soft value
    _critic_preferring(model.critic_target, lambda o: cloned)
    value = _next_value(model, model._changes(), obs, torch.tensor(0.0))
    torch.testing.assert_close(value, torch.zeros_like(value))


def test_the_kept_clone_stays_frozen_while_the_actor_trains_and_reloads_with_the_policy(tmp_path):
    model = _cloned_chooser()
    kept = [p.detach().clone() for p in model.policy.clone_actor.parameters()]
    model.learn(150)
    assert model._changes().clone_actor is model.policy.clone_actor
    assert all(torch.equal(a, b) for a, b in zip(kept, model.policy.clone_actor.parameters(), strict=True))
    assert any(not torch.equal(a, b) for a, b in zip(kept, model.actor.parameters(), strict=True))
    model.save(tmp_path / "policy.zip")
    loaded = DemoSAC.load(tmp_path / "policy.zip", device="cpu")
    assert all(torch.equal(a, b) for a, b in zip(kept, loaded.policy.clone_actor.parameters(), strict=True))


def test_a_policy_without_the_clone_refuses_to_choose():
    model = DemoSAC("MlpPolicy", ENV, seed=0, policy_kwargs={"net_arch": [8]})
    assert model.policy.clone_actor is None and model._changes() == Changes()
    with pytest.raises(ConfigError, match="clone_choice"):
        model.policy.keep_clone()
