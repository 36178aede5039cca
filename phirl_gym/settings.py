"""A training run's config, :class:`RunConfig`: how its settings resolve and which combinations are refused.

Its settings come in groups (:mod:`phirl_gym.setting_groups`) and from three layers, resolved once by
:meth:`RunConfig.resolved`: the field defaults of the groups and of :class:`~phirl_gym.TrainerConfig`,
the task's preset file
(:mod:`phirl_gym.presets`: its ``run``, ``trainer`` and ``algo`` tables), then what the user gave. A run
stores the resolved config as ``config.json``, so it says what it actually used.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from phirl_gym import _core
from phirl_gym._typecheck import check_types, check_value
from phirl_gym.config import TrainerConfig
from phirl_gym.errors import ConfigError
from phirl_gym.presets import preset, presets
from phirl_gym.reward_kinds import ENV_REWARD, REWARD_KINDS
from phirl_gym.setting_groups import (
    GROUPS,
    TABLES,
    TOP_LEVEL,
    DataSettings,
    DemoSettings,
    EpisodeSettings,
    EvalSettings,
    LoopSettings,
    OnlineSettings,
    RewardSettings,
    RoundSettings,
    flatten,
    merged,
    nest,
    settings,
)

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
#: TrainerConfig fields that are reward settings (``reward.level_weight``, ``reward.level_from``): a run
#: config's trainer table does not hold them.
REWARD_IN_TRAINER = ("level_weight", "level_from")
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
#: Which demos behaviour cloning uses (RunConfig.demos.bc_demos).
BC_DEMOS = ("all", "successful", "shortest", "ranked")
#: The methods that train SAC on the env's own reward, with no discriminator.
ENV_REWARD_METHODS = ("dense", "sparse")
#: The discriminator's ``log π`` term (RunConfig.reward.disc_log_pi).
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

    Five settings of its own, eight groups of settings (:mod:`phirl_gym.setting_groups`) and two tables.
    Settings whose default is None take the env's value from its preset's ``run`` table
    (:meth:`resolved`). Build one from flat names with :meth:`of` or from a dict (flat or grouped) with
    :meth:`from_dict`.
    """

    env: str = "pointlift"
    """``lift`` or ``pointlift`` (any preset's name)."""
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
    seed: int = 0
    """Seeds the policy, the environments, the trainer and the callback."""
    timesteps: int = 30_000
    """Env steps to train for."""
    data: DataSettings = field(default_factory=DataSettings)
    """The demonstrations."""
    episodes: EpisodeSettings = field(default_factory=EpisodeSettings)
    """Training episodes' length and end."""
    reward: RewardSettings = field(default_factory=RewardSettings)
    """The policy's reward."""
    rounds: RoundSettings = field(default_factory=RoundSettings)
    """PHIRL's rounds."""
    demos: DemoSettings = field(default_factory=DemoSettings)
    """SAC's use of the demos besides the reward."""
    online: OnlineSettings = field(default_factory=OnlineSettings)
    """PHIRL's online step."""
    loop: LoopSettings = field(default_factory=LoopSettings)
    """The training loop."""
    eval: EvalSettings = field(default_factory=EvalSettings)
    """The policy's evaluations."""
    trainer: dict[str, Any] = field(default_factory=dict)
    """TrainerConfig fields overriding the env's defaults (resolved: every field but the reward's
    ``level_weight`` and ``level_from``, which are ``reward`` settings). Its ``seed`` is always the run's
    ``seed``."""
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the SB3 algorithm overriding the env's defaults (resolved: merged)."""

    @classmethod
    def of(cls, **settings: Any) -> RunConfig:
        """A config from settings by their flat names (``RunConfig.of(env="lift", bc_steps=0)``).

        Raises:
            ConfigError: An unknown name or a value of the wrong type, naming it.
        """
        return cls.from_dict(settings)

    def flat(self) -> dict[str, Any]:
        """Every setting by its flat name (``bc_steps``, not ``demos.bc_steps``), tables included."""
        return flatten(dataclasses.asdict(self))

    def replace(self, **settings: Any) -> RunConfig:
        """This config with the settings given by their flat names replaced (types are not checked)."""
        return _from_flat({**self.flat(), **settings})

    def resolved(self) -> RunConfig:
        """This config with every default filled in: loop settings, the full trainer config, SB3 kwargs.

        Idempotent (``c.resolved().resolved() == c.resolved()``) and JSON-plain (lists, not tuples).

        Raises:
            ConfigError: An unknown env or algo, or an invalid trainer field.
        """
        self._check_choices()
        given = self.flat()
        fill = {name: value for name, value in preset(self.env).run.items() if given[name] is None}
        if self.algo != "sac":  # no actor to clone into, no replay buffer to draw demos from
            fill.update({name: off for name, off in _NO_DEMO_USE.items() if given[name] is None})
        if not given["expert_in_replay"] and given["demo_batch_fraction"] is None:
            fill["demo_batch_fraction"] = 0.0
        if self.method in ENV_REWARD_METHODS:  # the env's reward over whole episodes: ending forfeits it
            fill.update(reward=ENV_REWARD, terminate_on_success=False)
        if self.method == "gail":  # D(s, a) = σ(g(s, a)): no log π in the logit, reward −log(1 − D)
            fill.update(reward="gail", disc_log_pi="none")
        if given["hold_success"] is None:  # held states only where episodes run on past success
            fill["hold_success"] = not fill.get("terminate_on_success", given["terminate_on_success"])
        if self.method != "phirl":  # no reward to label for: one grid can set the step for every method
            fill["online_every"] = 0
        fill.update(self._resolved_demo_choice(given, fill))
        if given["disc_log_pi_floor"] == -math.inf:
            fill["disc_log_pi_floor"] = None  # unbounded
        if self.method == "bc" and not given["bc_steps"]:
            fill["bc_steps"] = BC_STEPS
        if self.algo == "ppo" and given["overlap_updates"] is None:
            fill["overlap_updates"] = False
        trainer = self.trainer_config().to_dict()
        return _from_flat(
            {
                **given,
                **fill,
                **self._reward_weights(),
                "trainer": _plain({k: v for k, v in trainer.items() if k not in REWARD_IN_TRAINER}),
                "online_demos": _plain(given["online_demos"]),
                "algo_kwargs": _plain(merged(preset(self.env).algo_kwargs(self.algo), self.algo_kwargs)),
            }
        )

    def _resolved_demo_choice(self, given: dict[str, Any], fill: dict[str, Any]) -> dict[str, Any]:
        """``bc_demos`` with the ``shape_warmup`` and ``bc_keep`` it implies.

        ``given`` is this config by flat name (:meth:`flat`), ``fill`` the defaults resolved so far.

        PHIRL always keeps its warm-up (its reward's); another method warms a reward up only for a
        ``ranked`` clone. Only ``shortest`` and ``ranked`` keep a share of the demos. Without ``bc_demos``,
        PHIRL ranks them where a warm-up, a clone and ``bc_keep`` below 1 meet (Lift's default), BC alone
        where ``shape_warmup`` and ``bc_keep`` are both given, and the other methods clone every demo.
        """
        merged = {**given, **fill}
        clones = bool(merged["bc_steps"] or merged["bc_weight"]) or self.method == "bc"
        choice, out = given["bc_demos"], {}
        if choice is None:
            if self.method == "bc":
                out = {name: off for name, off in _NO_RANKING.items() if given[name] is None}
                merged.update(out)
            ranks = self.method in ("phirl", "bc") and clones and merged["shape_warmup"]
            choice = "ranked" if ranks and merged["bc_keep"] < 1 else "all"
        if choice != "ranked" and self.method != "phirl":
            out["shape_warmup"] = 0
        # a share asked for where no share is kept is refused by validate(), not dropped, except where
        # the method itself clones every demo (AIRL, GAIL, dense and sparse without bc_demos)
        asked = given["bc_keep"] is not None and (
            given["bc_demos"] is not None or self.method in ("phirl", "bc")
        )
        if choice in ("all", "successful") and not asked:
            out["bc_keep"] = 1.0
        return {**out, "bc_demos": choice}

    def _reward_weights(self) -> dict[str, float]:
        """The reward's ``level_weight`` and ``level_from``: given, else the preset's, else the trainer's."""
        run, defaults = preset(self.env).run, TrainerConfig()
        return {
            name: value
            if (value := getattr(self.reward, name)) is not None
            else run.get(name, getattr(defaults, name))
            for name in REWARD_IN_TRAINER
        }

    def _trainer_base(self) -> TrainerConfig:
        """The env's trainer defaults, then this config's trainer table, the reward's weights and the seed."""
        fields = {**preset(self.env).trainer, **self.trainer, **self._reward_weights(), "seed": self.seed}
        return TrainerConfig.from_dict(fields)

    def trainer_config(self) -> TrainerConfig:
        """The trainer config: env defaults, then overrides, then AIRL's own settings.

        AIRL has no shaping, so its shaping weights are 0 and its discriminator always sees and trains ``h``.
        """
        self._check_choices()
        config = self._trainer_base()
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
        config = self._trainer_base()
        if self.method == "airl":
            phirl = RunConfig(env=self.env, seed=self.seed)._trainer_base()
            config = dataclasses.replace(config, **{name: getattr(phirl, name) for name in _AIRL_TRAINER})
        return config

    def validate(self) -> None:
        """Raise ConfigError naming the first invalid field."""
        self._check_choices()
        resolved = self.resolved().flat()
        for name, low in _LOWEST.items():
            value = resolved[name]
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        try:  # the core's own checks of the trainer fields (ranges, combinations), before any run starts
            _core.Trainer(1, self.trainer_config())
        except ConfigError as err:
            raise ConfigError(f"trainer: {err}") from None
        rate = self.reward.policy_rate
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0.0 < rate <= 1.0:
            raise ConfigError(f"policy_reward_rate must be a number in (0, 1], got {rate!r}")
        for name in ("bc_weight", "demo_batch_fraction"):
            value = resolved[name]
            top = 1.0 if name == "demo_batch_fraction" else math.inf
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= top:
                raise ConfigError(f"{name} must be a number in [0, {top:g}], got {value!r}")
        floor = self.reward.disc_log_pi_floor
        if floor is not None and (math.isnan(floor) or floor == math.inf):
            raise ConfigError(f"disc_log_pi_floor must be a finite number or -inf, got {floor!r}")
        self._check_sac_settings(resolved)
        if not self.data.dataset:
            raise ConfigError("a dataset is required (--dataset)")
        if self.method == "phirl" and not self.data.annotations:
            raise ConfigError("method phirl needs progress annotations (--annotations)")
        if resolved["bc_demos"] == "ranked" and not self.data.annotations:
            raise ConfigError(
                "bc_demos: ranked demos are ranked by a reward fitted to progress labels; set annotations"
            )
        if resolved["hold_success"] and resolved["terminate_on_success"]:
            raise ConfigError(
                "hold_success: episodes that end at success hold no state; set terminate_on_success false"
            )
        if resolved["reward"] == ENV_REWARD and self.method not in ENV_REWARD_METHODS:  # they resolve to it
            raise ConfigError(f"reward: {ENV_REWARD!r} is methods dense's and sparse's reward, no other's")
        if resolved["reward"] == "gail" and self.method != "gail":  # gail resolves to it
            raise ConfigError(
                "reward: 'gail' is method gail's reward (a discriminator of states and actions)"
            )
        if self.method == "gail" and resolved["terminate_on_success"]:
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
        rate = self.loop.updates_per_step
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0.0 < rate < math.inf:
            raise ConfigError(f"updates_per_step must be a positive number, got {rate!r}")
        per_joint_step = rate * (self.loop.n_envs or 1)
        if per_joint_step >= 1 and math.isclose(per_joint_step, round(per_joint_step)):
            return 1, round(per_joint_step)
        if per_joint_step < 1 and math.isclose(1 / per_joint_step, round(1 / per_joint_step)):
            return round(1 / per_joint_step), 1
        raise ConfigError(
            f"updates_per_step: {rate} with n_envs {self.loop.n_envs} gives {per_joint_step:g} gradient "
            "steps per joint env step; it or its inverse must be a whole number"
        )

    def _check_sac_settings(self, resolved: dict[str, Any]) -> None:
        if resolved["method"] in ("bc", *ENV_REWARD_METHODS) and resolved["algo"] != "sac":
            raise ConfigError(f"method {resolved['method']}: a SAC baseline; set algo sac")
        _from_flat(resolved).sac_schedule()
        for name in (
            "bc_steps",
            "bc_weight",
            "bc_q_filter",
            "bc_q_scale",
            "critic_warmup_steps",
            "demo_batch_fraction",
        ):
            if resolved[name] and resolved["algo"] != "sac":
                raise ConfigError(f"{name}: only SAC's actor and replay buffer take demos this way")
        keep = resolved["bc_keep"]
        if isinstance(keep, bool) or not isinstance(keep, int | float) or not 0.0 < keep <= 1.0:
            raise ConfigError(f"bc_keep must be a number in (0, 1], got {keep!r}")
        clones = resolved["bc_steps"] or resolved["bc_weight"]
        if keep < 1 and not clones:
            raise ConfigError(
                "bc_keep: chooses the demos behaviour cloning uses; set bc_steps or bc_weight above 0"
            )
        if resolved["bc_demos"] != "all" and not clones:
            raise ConfigError(
                f"bc_demos: {resolved['bc_demos']!r} chooses the demos behaviour cloning uses; set bc_steps "
                "or bc_weight above 0"
            )
        if keep < 1 and resolved["bc_demos"] not in ("shortest", "ranked"):
            raise ConfigError(
                f"bc_keep: bc_demos {resolved['bc_demos']!r} keeps no share of the demos; set bc_demos "
                "shortest or ranked (with shape_warmup above 0)"
            )
        if resolved["bc_demos"] == "ranked" and not resolved["shape_warmup"]:
            raise ConfigError(
                "bc_demos: ranked ranks the demos by PHIRL's reward after its progress warm-up; "
                "set shape_warmup above 0"
            )
        for name, job in (("bc_q_filter", "filters"), ("bc_q_scale", "scales")):
            if resolved[name] and not resolved["bc_weight"]:
                raise ConfigError(f"{name}: {job} the BC term; set bc_weight above 0")
        policy_kwargs = resolved["algo_kwargs"].get("policy_kwargs") or {}
        if policy_kwargs.get("clone_choice") and not resolved["bc_steps"]:
            raise ConfigError(
                "algo_kwargs.policy_kwargs.clone_choice: the clone proposes actions; set bc_steps above 0"
            )
        if not 0.0 < resolved["bc_std"] < 1.0:
            raise ConfigError(f"bc_std must be a number in (0, 1), got {resolved['bc_std']!r}")
        if resolved["demo_batch_fraction"] and not resolved["expert_in_replay"]:
            raise ConfigError("demo_batch_fraction: needs the demos in the replay buffer (expert_in_replay)")
        if resolved["overlap_updates"] and not (resolved["algo"] == "sac" and resolved["subproc_envs"]):
            raise ConfigError("overlap_updates: needs algo sac with subproc_envs")
        for name in ("train_freq", "gradient_steps"):
            if name in resolved["algo_kwargs"]:
                raise ConfigError(f"algo_kwargs.{name}: set updates_per_step instead")

    def _check_online_demos(self) -> None:
        pairs = self.online.demos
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
        given = self.flat()
        for name, allowed in choices().items():
            value = given[name]
            unset = value is None and (name in preset(self.env).run or name == "bc_demos")
            if value not in allowed and not unset:
                raise ConfigError(f"{name} must be one of {sorted(allowed)}, got {value!r}")

    def differences(self, other: RunConfig, ignore: Collection[str] = ()) -> dict[str, tuple[Any, Any]]:
        """Settings (by flat name, but those in ``ignore``) where this config and ``other`` differ."""
        mine, theirs = self.flat(), other.flat()
        return {
            name: (mine[name], theirs[name])
            for name in mine
            if name not in ignore and mine[name] != theirs[name]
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
        return {} if self.episodes.horizon is None else {"horizon": self.episodes.horizon}

    def training_env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the training envs: :meth:`env_kwargs`, without reward shaping for ``sparse``.

        Evaluations always use :meth:`env_kwargs`, so every method's env reward is the same dense one.
        """
        return {**self.env_kwargs(), **({"reward_shaping": False} if self.method == "sparse" else {})}

    def to_json(self) -> str:
        """Stable JSON text."""
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunConfig:
        """Build from a dict (parsed JSON or TOML) of grouped tables, flat names or both.

        Raises:
            ConfigError: An unknown setting, a value of the wrong type, or a reward setting given in the
                trainer table, naming it.
        """
        nested = nest(data)
        hints = typing.get_type_hints(cls)
        for name in (*TOP_LEVEL, *TABLES):
            if name in nested:
                check_value(name, nested[name], hints[name])
        for name, value in flatten({g: t for g, t in nested.items() if g in GROUPS}).items():
            check_value(name, value, settings()[name].hint)
        trainer = nested.get("trainer", {})
        check_types(TrainerConfig, trainer, prefix="trainer.")
        for name in REWARD_IN_TRAINER:
            if name in trainer:
                raise ConfigError(f"trainer.{name}: a reward setting; set {name} (reward.{name}) instead")
        return _from_nested(nested)

    @classmethod
    def from_stored(cls, data: Mapping[str, Any]) -> RunConfig:
        """Build from a run's stored ``config.json``, grouped or written before the groups (flat).

        It was resolved when written, so a setting it lacks was added later: the setting takes the value
        that applied before it existed (TrainerConfig's own default for a trainer field, ``_LEGACY_RUN``'s
        for a run setting), not the env's current default, and a resume then sees that the run was
        trained otherwise. A flat config's trainer table still holds the reward's weights; they move to
        ``reward``.
        """
        given = flatten(nest(data))
        given = {**{k: v for k, v in _LEGACY_RUN.items() if k not in given}, **given}
        trainer = dict(given.get("trainer") or {})
        if trainer:
            missing = [f for f in dataclasses.fields(TrainerConfig) if f.name not in trainer]
            legacy = {f.name: f.default for f in missing if f.default is not dataclasses.MISSING}
            trainer = {**_plain(legacy), **trainer}
            for name in REWARD_IN_TRAINER:
                value = trainer.pop(name, None)
                if given.get(name) is None and value is not None:
                    given[name] = value
            given["trainer"] = trainer
        return cls.from_dict(given)


def _from_nested(nested: Mapping[str, Any]) -> RunConfig:
    """A RunConfig of :func:`~phirl_gym.setting_groups.nest`'s output (no checks)."""
    top = {name: nested[name] for name in (*TOP_LEVEL, *TABLES) if name in nested}
    groups = {name: cls(**nested.get(name, {})) for name, cls in GROUPS.items()}
    return RunConfig(**top, **groups)


def _from_flat(flat: Mapping[str, Any]) -> RunConfig:
    """A RunConfig of settings by flat name (no type checks)."""
    return _from_nested(nest(flat))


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
