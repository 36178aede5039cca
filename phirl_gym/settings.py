"""Every setting of a training run in one place: :class:`RunConfig` and its per-env defaults.

A run's settings come from three layers, resolved once by :meth:`RunConfig.resolved`: the field
defaults of :class:`RunConfig` and :class:`~phirl_gym.TrainerConfig`, the task's preset file
(:mod:`phirl_gym.presets`: its ``run``, ``trainer`` and ``algo`` tables), then what the user gave. A run
stores the resolved config as ``config.json``, so it says what it actually used.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any

from phirl_gym import _core
from phirl_gym._typecheck import check_types
from phirl_gym.config import TrainerConfig
from phirl_gym.errors import ConfigError
from phirl_gym.presets import preset, presets
from phirl_gym.reward_kinds import ENV_REWARD, REWARD_KINDS

#: Adam steps of the BC baseline (``method = "bc"``) when ``bc_steps`` does not say: on Lift PH the fit's
#: mean squared error was 0.015, 0.017, 0.012 and 0.010 after 2000-8000 steps, flat by then (see
#: docs/experiments/lift_clone.md).
BC_STEPS = 10_000
#: The demo use only SAC takes, switched off: what PPO resolves these fields' env defaults to.
_NO_DEMO_USE: dict[str, Any] = {"bc_steps": 0, "bc_weight": 0.0, "demo_batch_fraction": 0.0, "bc_keep": 1.0}
#: A run that ranks no demos (``bc_keep``) and needs no warm-up for it.
_NO_RANKING: dict[str, Any] = {"shape_warmup": 0, "bc_keep": 1.0}
#: Run fields whose stored value, when a run's ``config.json`` lacks them, is the one that applied before
#: they existed (not the env's current default).
_LEGACY_RUN: dict[str, Any] = {"bc_keep": 1.0}
#: AIRL's trainer: PHIRL's with no shaping, its discriminator seeing and training the potential ``h``.
_AIRL_TRAINER: dict[str, Any] = {
    "w_r": 0.0,
    "w_rr": 0.0,
    "w_phi": 0.0,
    "w_rank": 0.0,
    "disc_trains_potential": True,
    "disc_sees_potential": True,
}
#: GAIL's trainer: a discriminator whose logit is ``g(s, a)`` alone (no shaping, no potential in it).
_GAIL_TRAINER: dict[str, Any] = {
    **{name: 0.0 for name in ("w_r", "w_rr", "w_phi", "w_rank")},
    "disc_trains_potential": False,
    "disc_sees_potential": False,
}
#: Which demos behaviour cloning uses (RunConfig.bc_demos).
BC_DEMOS = ("all", "successful", "shortest", "ranked")
#: The methods that train SAC on the env's own reward, with no discriminator.
ENV_REWARD_METHODS = ("dense", "sparse")
#: The discriminator's ``log π`` term (RunConfig.disc_log_pi).
LOG_PI_MODES = ("policy", "alpha", "none")
#: Loop settings that must be whole numbers of at least this much.
_LOWEST = {
    "timesteps": 1,
    "n_envs": 1,
    "update_every": 1,
    "policy_window": 1,
    "eval_every": 0,
    "eval_episodes": 1,
    "online_every": 0,
    "online_rollouts": 1,
    "shape_warmup": 0,
    "checkpoint_every": 0,
    "bc_steps": 0,
    "critic_warmup_steps": 0,
    "torch_threads": 1,
}
#: The allowed values of the RunConfig fields that take one of a few, but ``env`` (:func:`choices`).
_CHOICES: dict[str, tuple[str, ...]] = {
    "method": ("phirl", "airl", "gail", "bc", "dense", "sparse"),
    "algo": ("sac", "ppo"),
    "reward": (*REWARD_KINDS, ENV_REWARD),
    "disc_log_pi": LOG_PI_MODES,
    "bc_demos": BC_DEMOS,
}


def choices() -> dict[str, tuple[str, ...]]:
    """The allowed values of the RunConfig fields that take one of a few; ``env``: the presets' names."""
    return {"env": tuple(presets()), **_CHOICES}


@dataclass
class RunConfig:
    """Everything that defines a training run (stored resolved as ``config.json``; a resume must match it).

    Fields whose default is None take the env's value from its preset's ``run`` table (:meth:`resolved`);
    ``hold_success`` holds the demos' last states whenever episodes do not end at success.
    """

    env: str = "pointlift"
    """``lift`` or ``pointlift``."""
    dataset: str = ""
    """robomimic HDF5 file of demonstrations."""
    annotations: str = ""
    """Progress annotations (project JSON file or the authors' folder); unused by AIRL."""
    method: str = "phirl"
    """``phirl``; ``airl`` (the same run with every shaping weight 0); ``gail`` (GAIL off-policy, as DAC:
    a discriminator ``D(s, a) = σ(g(s, a))`` of states and actions, with no potential and no ``log π`` in
    its logit, and the policy reward ``−log(1 − D)``; whole-horizon episodes only, where the successful
    demos' held last states stand in for DAC's absorbing state); ``bc`` (behaviour cloning of the
    demos into SAC's actor for ``bc_steps`` Adam steps, default 10,000, and no RL: the baseline a user
    tries first); ``dense`` (SAC on the env's own reward, robosuite's dense one on Lift, with the demos
    and their recorded rewards in the replay buffer; no discriminator); or ``sparse`` (the same on the
    env's sparse success reward, 1 at each step the task is done, which is what a user with a success
    detector has: the training envs run without reward shaping, the demos' rewards are their recorded
    ones turned into that success signal, and evaluations still report the dense reward)."""
    algo: str = "sac"
    """``sac`` or ``ppo``."""
    timesteps: int = 30_000
    """Env steps to train for."""
    seed: int = 0
    """Seeds the policy, the environments, the trainer and the callback."""
    n_envs: int | None = None
    """Training environments stepped together (default: the env's, PointLift 1, Lift 2)."""
    subproc_envs: bool | None = None
    """Step each training environment in its own process (SB3's ``SubprocVecEnv``), so that ``n_envs``
    of them step in parallel on as many cores; otherwise all in this process. Default: the env's
    (PointLift no, Lift yes)."""
    updates_per_step: float | None = None
    """SAC: gradient steps per env step (the update-to-data ratio; default: the env's, PointLift 1, Lift
    0.5). SB3 steps the ``n_envs`` envs together, so ``updates_per_step * n_envs`` gradient steps follow
    each joint step (or one every ``1 / (updates_per_step * n_envs)`` joint steps); either must be a whole
    number."""
    overlap_updates: bool | None = None
    """SAC with ``subproc_envs``: run the gradient steps while the envs step, instead of after
    (phirl_gym/overlap.py; the updates then see the replay buffer one joint step behind). Default: the
    env's (PointLift no, Lift yes; PPO never)."""
    horizon: int | None = None
    """Episode length (default: the env's own, 300 for Lift, 50 for PointLift)."""
    filter_key: str | None = None
    """Use only the demos of this dataset mask."""
    trainer: dict[str, Any] = field(default_factory=dict)
    """TrainerConfig fields overriding the env's defaults (resolved: every field). Its ``seed`` is always
    the run's ``seed``."""
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the SB3 algorithm overriding the env's defaults (resolved: merged)."""
    update_every: int | None = None
    """SAC: env steps between PHIRL rounds."""
    policy_window: int | None = None
    """SAC: recent replay rows (each holds ``n_envs`` transitions) a round's policy set is drawn from
    (recent, so that their actions are close to the current policy's)."""
    policy_reward_rate: float = 1.0
    """How far the reward the policy is trained on moves toward the discriminator's after each round: 1
    (AIRL's) trains the policy on the current reward net; below 1 on a Polyak average of its history
    (time constant about ``update_every / rate`` env steps), so the policy answers the average
    discriminator instead of chasing the latest one. The saved ``reward.safetensors`` is the trainer's."""
    expert_in_replay: bool = True
    """SAC: put the demonstration transitions into the replay buffer too (as in DAC); their rewards are
    computed at sample time like every other transition."""
    demo_batch_fraction: float | None = None
    """SAC with ``expert_in_replay``: share of every SAC batch drawn from the demonstration rows (RLPD's
    symmetric sampling is 0.5); 0: uniform over all rows, where demos are a share that shrinks as the
    buffer fills. Default: the env's (PointLift 0, Lift 0.5; 0 for PPO or without ``expert_in_replay``)."""
    bc_steps: int | None = None
    """SAC: before training, fit the actor's deterministic action to the demos' (mean squared error) for
    this many Adam steps (phirl_gym/bc.py): a BC-initialised actor. 0: none. Default: the env's (PointLift
    0, Lift 10,000; 0 for PPO)."""
    bc_weight: float | None = None
    """SAC: add this times the actor's mean squared error on a demo batch to every actor update
    (phirl_gym/bc.py, as TD3+BC); 0: none. Default: the env's (PointLift 0, Lift 100; 0 for PPO)."""
    bc_q_filter: bool = False
    """SAC with ``bc_weight``: count a demo's error only where the critic values the demo's action above
    the actor's (the Q filter of Nair et al., 2018): the learned reward, through the critic, decides
    which demo actions the actor keeps."""
    bc_keep: float | None = None
    """PHIRL with ``shape_warmup``, SAC with ``bc_steps`` or ``bc_weight``: clone (and keep with the BC
    term) only this share of the demos, those the warmed-up potential sees gain the most progress per
    step (phirl_gym/bc.py; the run's ``bc_demos.json`` lists the ranking). The replay buffer and the
    discriminator still get every demo. 1: every demo. Default: the env's (PointLift 1, Lift 0.5); 1
    for PPO, without a warm-up or a BC step, and for every other method: AIRL and dense SAC have no
    progress labels, and BC alone (``method = "bc"``) ranks the demos only when ``shape_warmup`` and this
    are set (the BC baseline of the ranked demos)."""
    bc_demos: str | None = None
    """SAC with ``bc_steps`` or ``bc_weight``, and BC alone: which demos the clone and the BC term use
    (the replay buffer and the discriminator still get every demo). ``all``; ``successful`` (the demos
    whose ``success`` attribute is not false: a success detector's choice, no labels); ``shortest`` (the
    successful demos, shortest first, up to the ``bc_keep`` share of all demos: the label-free control of
    ``ranked``); or ``ranked`` (the ``bc_keep`` share the warmed-up potential sees gain the most progress
    per step; it needs the progress labels, and for a method other than PHIRL a PHIRL reward is warmed up
    for ``shape_warmup`` steps only to rank the demos, so that every method can start from PHIRL's clone).
    Default: ``ranked`` where ``bc_keep`` resolves below 1 (PHIRL on Lift), else ``all``."""
    critic_warmup_steps: int = 0
    """SAC: the first this many gradient steps train the critic only; the actor (the clone, with
    ``bc_steps``) is held, so that it follows a critic that has learned its values, not a random one."""
    normalize_reward: bool = True
    """PPO: divide relabelled rewards by their running std."""
    reward: str | None = None
    """Reward the policy is trained on: ``f`` (AIRL's), ``g``, ``f_neg``: ``f`` with ``g`` mapped through
    ``log σ`` (monotone, never positive), so that the ``g`` part never pays the policy for staying near
    the demos' states instead of ending the episode at success; or ``f_neg_level``: ``f_neg`` plus
    ``level_weight·h(s')`` (a trainer setting), which pays staying at a high potential in episodes that run
    the whole horizon; or ``f_neg_top``: the level paid only above a threshold near success (trainer
    setting ``level_from``), so that hovering at intermediate progress earns none (docs/method.md,
    "Reward net"); or ``env``, the env's own reward (method ``dense``, and only it). Default: the env's
    (``f_neg_top`` on both); method ``dense`` always ``env``, whatever is set, so that one grid can set
    the reward of every other method."""
    checkpoint_every: int = 10_000
    """Env steps between checkpoints (0: none)."""
    torch_threads: int = 1
    """Threads of torch (small policy nets run fastest single-threaded)."""
    eval_every: int | None = None
    """Every this many env steps (and at the end), evaluate the current deterministic policy on
    ``eval_episodes`` episodes of a separate env (fixed seed) and append the result to ``eval_curve.csv``;
    the best policy so far is kept as ``policy_best.zip`` (``policy.zip`` is the final one). 0: only at
    the end."""
    eval_episodes: int | None = None
    """Episodes of each evaluation."""
    disc_log_pi: str = "alpha"
    """The ``log π(a|s)`` term of the discriminator's logit ``f − log π``: ``policy`` (AIRL's), ``alpha``
    (scaled by SAC's entropy coefficient, as max-ent consistency suggests; PPO: as ``policy``) or
    ``none`` (a state-only discriminator, logit ``f``)."""
    disc_log_pi_floor: float | None = -10.0
    """Lower bound on ``log π(a|s)`` in the discriminator's logit (the metrics log it unbounded). Once
    SAC's policy is near-deterministic, the demos' actions get ``log π`` of -100 or less; the logit then
    separates demos by that term alone, and under label smoothing the discriminator drives ``g`` on the
    demos far down to offset it. None, or ``-inf`` where a file cannot say None (TOML): unbounded
    (AIRL's)."""
    hold_success: bool | None = None
    """Extend each successful demonstration with its final state held until the horizon (an absorbing
    self-loop, as DAC's absorbing state), so the discriminator has seen staying at success: demos stop at
    their first success, training episodes run on. Default: whenever episodes do not end at success
    (``terminate_on_success``): by default on both envs."""
    keep_terminal_potential: bool = False
    """Compute ``f`` as if no transition were terminal: the potential of the state an episode terminates
    in is kept (``f = g + γh(s') − h(s)`` on the last step too) instead of zeroed. With
    ``terminate_on_success`` (the envs here end episodes no other way), ending at success then keeps the
    progress reached instead of paying back ``h``; the demos' ends are not terminal either."""
    terminate_on_success: bool | None = None
    """End training episodes at the first success, as the demonstrations end (their last transition is
    then terminal too, so ``f`` there is ``g − h``). Evaluations always run whole episodes. The env's
    success signal then tells the policy where the task ends, which a constant reward can exploit (a
    constant −1 solves PointLift so; docs/experiments/termination.md). Default: no on both envs (Lift's
    whole-horizon episodes taught its policy to hold the cube, which robosuite's dense reward pays;
    docs/experiments/lift_whole_horizon.md). Method ``dense`` never ends at success, whatever is set: its
    positive dense reward would make ending the episode a loss."""
    shape_warmup: int | None = None
    """PHIRL: shaping steps on the annotated demos before training starts (their states first set the
    observation normaliser), so the policy's first rewards already follow progress, and ``bc_keep`` can
    rank the demos; 0: none. Default: the env's (PointLift 0, Lift 200); 0 for every other method (BC
    alone warms a reward up only to rank its demos, ``bc_keep``)."""
    online_every: int | None = None
    """PHIRL's optional online step (Algorithm 1, line 10): every this many env steps the policy plays
    ``online_rollouts`` episodes in a separate env, simulated annotators label them from the env's oracle
    progress, and they join the annotated demos; 0: off. AIRL, with nothing to annotate for, resolves it to
    0 (its ``config.json`` says so), so one grid can set it for every method."""
    online_rollouts: int = 1
    """Episodes annotated at each online step."""
    online_demos: list[list[str]] = field(default_factory=list)
    """PHIRL's online step with people: labelled policy rollouts, as ``[dataset, annotations]`` pairs of
    files (``phirl rollouts`` writes the dataset; ``phirl annotate``, or a person with ``phirl label``, the
    annotations). Their annotated demos join the trainer's as online demos (at most half of each shaping
    step), on a fresh run and on every resume; a resume may add pairs (``phirl train --resume
    --online-demos D A``), which ``config.json`` then keeps. AIRL, which has no progress shaping, refuses
    them."""

    def resolved(self) -> RunConfig:
        """This config with every default filled in: loop fields, the full trainer config, SB3 kwargs.

        Idempotent (``c.resolved().resolved() == c.resolved()``) and JSON-plain (lists, not tuples).

        Raises:
            ConfigError: An unknown env or algo, or an invalid trainer field.
        """
        self._check_choices()
        loop = {name: value for name, value in preset(self.env).run.items() if getattr(self, name) is None}
        if self.algo != "sac":  # no actor to clone into, no replay buffer to draw demos from
            loop.update({name: off for name, off in _NO_DEMO_USE.items() if getattr(self, name) is None})
        if not self.expert_in_replay and self.demo_batch_fraction is None:
            loop["demo_batch_fraction"] = 0.0
        if self.method in ENV_REWARD_METHODS:  # the env's reward over whole episodes: ending forfeits it
            loop.update(reward=ENV_REWARD, terminate_on_success=False)
        if self.method == "gail":  # D(s, a) = σ(g(s, a)): no log π in the logit, reward −log(1 − D)
            loop.update(reward="gail", disc_log_pi="none")
        if self.hold_success is None:  # held states only where episodes run on past success
            loop["hold_success"] = not loop.get("terminate_on_success", self.terminate_on_success)
        if self.method != "phirl":  # no reward to label for: one grid can set the step for every method
            loop["online_every"] = 0
        loop.update(self._resolved_demo_choice(loop))
        if self.disc_log_pi_floor == -math.inf:
            loop["disc_log_pi_floor"] = None  # unbounded
        if self.method == "bc" and not self.bc_steps:
            loop["bc_steps"] = BC_STEPS
        if self.algo == "ppo" and self.overlap_updates is None:
            loop["overlap_updates"] = False
        return dataclasses.replace(
            self,
            **loop,
            trainer=_plain(self.trainer_config().to_dict()),
            online_demos=_plain(self.online_demos),
            algo_kwargs=_plain({**preset(self.env).algo_kwargs(self.algo), **self.algo_kwargs}),
        )

    def _resolved_demo_choice(self, loop: dict[str, Any]) -> dict[str, Any]:
        """``bc_demos`` with the ``shape_warmup`` and ``bc_keep`` it implies, over the defaults in ``loop``.

        PHIRL always keeps its warm-up (its reward's); another method warms a reward up only for a
        ``ranked`` clone. Only ``shortest`` and ``ranked`` keep a share of the demos. Without ``bc_demos``,
        PHIRL ranks them where a warm-up, a clone and ``bc_keep`` below 1 meet (Lift's default), BC alone
        where ``shape_warmup`` and ``bc_keep`` are both given, and the other methods clone every demo.
        """
        merged = {**self.__dict__, **loop}
        clones = bool(merged["bc_steps"] or merged["bc_weight"]) or self.method == "bc"
        choice, out = self.bc_demos, {}
        if choice is None:
            if self.method == "bc":
                out = {name: off for name, off in _NO_RANKING.items() if getattr(self, name) is None}
                merged.update(out)
            ranks = self.method in ("phirl", "bc") and clones and merged["shape_warmup"]
            choice = "ranked" if ranks and merged["bc_keep"] < 1 else "all"
        if choice != "ranked" and self.method != "phirl":
            out["shape_warmup"] = 0
        # a share asked for where no share is kept is refused by validate(), not dropped, except where
        # the method itself clones every demo (AIRL, GAIL, dense and sparse without bc_demos)
        asked = self.bc_keep is not None and (self.bc_demos is not None or self.method in ("phirl", "bc"))
        if choice in ("all", "successful") and not asked:
            out["bc_keep"] = 1.0
        return {**out, "bc_demos": choice}

    def trainer_config(self) -> TrainerConfig:
        """The trainer config: env defaults, then overrides, then AIRL's own settings.

        AIRL has no shaping, so its shaping weights are 0 and its discriminator always sees and trains ``h``.
        """
        self._check_choices()
        config = TrainerConfig.from_dict({**preset(self.env).trainer, **self.trainer, "seed": self.seed})
        if self.method in ("airl", "gail"):
            config = dataclasses.replace(
                config, **(_AIRL_TRAINER if self.method == "airl" else _GAIL_TRAINER)
            )
        return config

    def ranking_trainer_config(self) -> TrainerConfig:
        """The PHIRL trainer a ranked clone (``bc_demos`` ``ranked``) ranks the demos with.

        This run's trainer config; for AIRL, whose own has no shaping, with PHIRL's shaping settings of the
        env restored, so that AIRL can start from the clone PHIRL's run of the seed starts from.
        """
        config = TrainerConfig.from_dict({**preset(self.env).trainer, **self.trainer, "seed": self.seed})
        if self.method == "airl":
            phirl = TrainerConfig.from_dict({**preset(self.env).trainer, "seed": self.seed})
            config = dataclasses.replace(config, **{name: getattr(phirl, name) for name in _AIRL_TRAINER})
        return config

    def validate(self) -> None:
        """Raise ConfigError naming the first invalid field."""
        self._check_choices()
        resolved = self.resolved()
        for name, low in _LOWEST.items():
            value = getattr(resolved, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        try:  # the core's own checks of the trainer fields (ranges, combinations), before any run starts
            _core.Trainer(1, self.trainer_config())
        except ConfigError as err:
            raise ConfigError(f"trainer: {err}") from None
        rate = self.policy_reward_rate
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0.0 < rate <= 1.0:
            raise ConfigError(f"policy_reward_rate must be a number in (0, 1], got {rate!r}")
        for name in ("bc_weight", "demo_batch_fraction"):
            value = getattr(resolved, name)
            top = 1.0 if name == "demo_batch_fraction" else math.inf
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= top:
                raise ConfigError(f"{name} must be a number in [0, {top:g}], got {value!r}")
        floor = self.disc_log_pi_floor
        if floor is not None and (math.isnan(floor) or floor == math.inf):
            raise ConfigError(f"disc_log_pi_floor must be a finite number or -inf, got {floor!r}")
        self._check_sac_settings(resolved)
        if not self.dataset:
            raise ConfigError("a dataset is required (--dataset)")
        if self.method == "phirl" and not self.annotations:
            raise ConfigError("method phirl needs progress annotations (--annotations)")
        if resolved.bc_demos == "ranked" and not self.annotations:
            raise ConfigError(
                "bc_demos: ranked demos are ranked by a reward fitted to progress labels; set annotations"
            )
        if resolved.hold_success and resolved.terminate_on_success:
            raise ConfigError(
                "hold_success: episodes that end at success hold no state; set terminate_on_success false"
            )
        if resolved.reward == ENV_REWARD and self.method not in ENV_REWARD_METHODS:  # they resolve to it
            raise ConfigError(f"reward: {ENV_REWARD!r} is methods dense's and sparse's reward, no other's")
        if resolved.reward == "gail" and self.method != "gail":  # gail resolves to it
            raise ConfigError(
                "reward: 'gail' is method gail's reward (a discriminator of states and actions)"
            )
        if self.method == "gail" and resolved.terminate_on_success:
            raise ConfigError(
                "terminate_on_success: method gail's reward −log(1 − D) is never negative, so ending an "
                "episode at success would forfeit reward (DAC's absorbing states are not implemented); "
                "run whole-horizon episodes"
            )
        if self.method == "gail" and self.algo != "sac":
            raise ConfigError("method gail: an off-policy baseline (DAC); set algo sac")
        self._check_online_demos()

    def sac_schedule(self) -> tuple[int, int]:
        """SAC's ``(train_freq, gradient_steps)`` for ``updates_per_step`` (of the resolved config).

        ``train_freq`` is joint env steps between updates, ``gradient_steps`` the steps of each.

        Raises:
            ConfigError: ``updates_per_step`` is not positive, or neither it times ``n_envs`` nor the
                inverse of that is a whole number.
        """
        rate = self.updates_per_step
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0.0 < rate < math.inf:
            raise ConfigError(f"updates_per_step must be a positive number, got {rate!r}")
        per_joint_step = rate * (self.n_envs or 1)
        if per_joint_step >= 1 and math.isclose(per_joint_step, round(per_joint_step)):
            return 1, round(per_joint_step)
        if per_joint_step < 1 and math.isclose(1 / per_joint_step, round(1 / per_joint_step)):
            return round(1 / per_joint_step), 1
        raise ConfigError(
            f"updates_per_step: {rate} with n_envs {self.n_envs} gives {per_joint_step:g} gradient steps per "
            "joint env step; it or its inverse must be a whole number"
        )

    def _check_sac_settings(self, resolved: RunConfig) -> None:
        if resolved.method in ("bc", *ENV_REWARD_METHODS) and resolved.algo != "sac":
            raise ConfigError(f"method {resolved.method}: a SAC baseline; set algo sac")
        resolved.sac_schedule()
        for name in ("bc_steps", "bc_weight", "bc_q_filter", "critic_warmup_steps", "demo_batch_fraction"):
            if getattr(resolved, name) and resolved.algo != "sac":
                raise ConfigError(f"{name}: only SAC's actor and replay buffer take demos this way")
        keep = resolved.bc_keep
        if isinstance(keep, bool) or not isinstance(keep, int | float) or not 0.0 < keep <= 1.0:
            raise ConfigError(f"bc_keep must be a number in (0, 1], got {keep!r}")
        clones = resolved.bc_steps or resolved.bc_weight
        if keep < 1 and not clones:
            raise ConfigError(
                "bc_keep: chooses the demos behaviour cloning uses; set bc_steps or bc_weight above 0"
            )
        if resolved.bc_demos != "all" and not clones:
            raise ConfigError(
                f"bc_demos: {resolved.bc_demos!r} chooses the demos behaviour cloning uses; set bc_steps or "
                "bc_weight above 0"
            )
        if keep < 1 and resolved.bc_demos not in ("shortest", "ranked"):
            raise ConfigError(
                f"bc_keep: bc_demos {resolved.bc_demos!r} keeps no share of the demos; set bc_demos "
                "shortest or ranked (with shape_warmup above 0)"
            )
        if resolved.bc_demos == "ranked" and not resolved.shape_warmup:
            raise ConfigError(
                "bc_demos: ranked ranks the demos by PHIRL's reward after its progress warm-up; "
                "set shape_warmup above 0"
            )
        if resolved.bc_q_filter and not resolved.bc_weight:
            raise ConfigError("bc_q_filter: filters the BC term; set bc_weight above 0")
        if resolved.demo_batch_fraction and not resolved.expert_in_replay:
            raise ConfigError("demo_batch_fraction: needs the demos in the replay buffer (expert_in_replay)")
        if resolved.overlap_updates and not (resolved.algo == "sac" and resolved.subproc_envs):
            raise ConfigError("overlap_updates: needs algo sac with subproc_envs")
        for name in ("train_freq", "gradient_steps"):
            if name in resolved.algo_kwargs:
                raise ConfigError(f"algo_kwargs.{name}: set updates_per_step instead")

    def _check_online_demos(self) -> None:
        pairs = self.online_demos
        if not isinstance(pairs, list | tuple):
            raise ConfigError(f"online_demos must be a list of [dataset, annotations] pairs, got {pairs!r}")
        for i, pair in enumerate(pairs):
            if not (
                isinstance(pair, list | tuple)
                and len(pair) == 2
                and all(isinstance(name, str) and name for name in pair)
            ):
                raise ConfigError(
                    f"online_demos[{i}] must be a [dataset, annotations] pair of files, got {pair!r}"
                )
            if list(pair) in [list(other) for other in pairs[:i]]:
                raise ConfigError(f"online_demos[{i}]: {list(pair)} is listed twice")
        if self.method != "phirl" and pairs:
            raise ConfigError(
                "online_demos: labelled rollouts feed PHIRL's progress shaping; "
                f"{self.method.upper()} has none"
            )

    def _check_choices(self) -> None:
        preset(self.env)  # an unknown env is refused first, naming the known ones
        for name, allowed in choices().items():
            value = getattr(self, name)
            unset = value is None and (name in preset(self.env).run or name == "bc_demos")
            if value not in allowed and not unset:
                raise ConfigError(f"{name} must be one of {sorted(allowed)}, got {value!r}")

    def differences(self, other: RunConfig, ignore: Collection[str] = ()) -> dict[str, tuple[Any, Any]]:
        """Fields (but those in ``ignore``) where this config and ``other`` differ, as ``(this, other)``."""
        return {
            f.name: (getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
            if f.name not in ignore and getattr(self, f.name) != getattr(other, f.name)
        }

    @property
    def env_id(self) -> str:
        """The gymnasium id of the run's env (its preset's ``env_id``).

        Raises:
            ConfigError: No preset is named ``env``.
        """
        return preset(self.env).env_id

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the run's env (its horizon, when the config sets one)."""
        return {} if self.horizon is None else {"horizon": self.horizon}

    def training_env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the training envs: :meth:`env_kwargs`, without reward shaping for ``sparse``.

        Evaluations always use :meth:`env_kwargs`, so every method's env reward is the same dense one.
        """
        return {**self.env_kwargs(), **({"reward_shaping": False} if self.method == "sparse" else {})}

    def to_json(self) -> str:
        """Stable JSON text."""
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """Build from a dict (parsed JSON), refusing unknown fields and values of the wrong type by name."""
        check_types(cls, data)
        check_types(TrainerConfig, data.get("trainer", {}), prefix="trainer.")
        return cls(**data)

    @classmethod
    def from_stored(cls, data: dict[str, Any]) -> RunConfig:
        """Build from a run's stored ``config.json``.

        It was resolved when written, so a field it lacks was added later: the field takes the value that
        applied before it existed (TrainerConfig's own default for a trainer field, ``_LEGACY_RUN``'s for a
        run field), not the env's current default, and a resume then sees that the run was trained
        otherwise.
        """
        data = {**{k: v for k, v in _LEGACY_RUN.items() if k not in data}, **data}
        trainer = data.get("trainer") or {}
        if trainer:
            missing = [f for f in dataclasses.fields(TrainerConfig) if f.name not in trainer]
            legacy = {f.name: f.default for f in missing if f.default is not dataclasses.MISSING}
            data = {**data, "trainer": {**_plain(legacy), **trainer}}
        return cls.from_dict(data)


def _plain(value: Any) -> Any:
    """``value`` as JSON would give it back (tuples become lists), so stored and fresh configs compare."""
    return json.loads(json.dumps(value))


__all__ = [
    "BC_DEMOS",
    "BC_STEPS",
    "ENV_REWARD_METHODS",
    "LOG_PI_MODES",
    "RunConfig",
    "choices",
]
