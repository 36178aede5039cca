"""The groups a run's settings come in, and each setting's one name.

A :class:`~phirl_gym.settings.RunConfig` has five settings of its own (``env``, ``method``, ``algo``,
``seed``, ``timesteps``), eight groups (``data``, ``episodes``, ``reward``, ``rounds``, ``demos``,
``online``, ``loop``, ``eval``) and two tables passed on whole (``trainer``, ``algo_kwargs``). A run's
``config.json`` is written in groups.

Every setting also has one flat name, unique over all groups: ``bc_steps`` is ``demos.bc_steps``,
``online_every`` is ``online.every``, ``reward`` is ``reward.kind``. Grids, preset ``[run]`` tables,
``phirl train`` flags, error messages and the configs written before the groups use it; :func:`nest`
takes either form, :func:`flatten` gives the flat one.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from phirl_gym.errors import ConfigError

#: The settings of a run that belong to no group.
TOP_LEVEL = ("env", "method", "algo", "seed", "timesteps")
#: The tables a run passes on whole: TrainerConfig fields, SB3 keyword arguments.
TABLES = ("trainer", "algo_kwargs")


def _flat(name: str) -> dict[str, Any]:
    """A field's metadata giving its flat name, where that is not the field's own."""
    return {"flat": name}


@dataclass
class DataSettings:
    """The demonstrations a run learns from."""

    dataset: str = ""
    """robomimic HDF5 file of demonstrations."""
    annotations: str = ""
    """Progress annotations (project JSON file or the authors' folder); unused by AIRL."""
    filter_key: str | None = None
    """Use only the demos of this dataset mask."""
    hold_success: bool | None = None
    """Extend each successful demonstration with its final state held until the horizon (an absorbing
    self-loop, as DAC's absorbing state), so the discriminator has seen staying at success: demos stop at
    their first success, training episodes run on. Default: whenever episodes do not end at success
    (``terminate_on_success``): by default on both envs."""


@dataclass
class EpisodeSettings:
    """How long a training episode runs and what ends it."""

    horizon: int | None = None
    """Episode length (default: the env's own, 300 for Lift, 50 for PointLift)."""
    terminate_on_success: bool | None = None
    """End training episodes at the first success, as the demonstrations end (their last transition is
    then terminal too, so ``f`` there is ``g − h``). Evaluations always run whole episodes. The env's
    success signal then tells the policy where the task ends, which a constant reward can exploit (a
    constant −1 solves PointLift so; docs/experiments/termination.md). Default: no on both envs (Lift's
    whole-horizon episodes taught its policy to hold the cube, which robosuite's dense reward pays;
    docs/experiments/lift_whole_horizon.md). Method ``dense`` never ends at success, whatever is set: its
    positive dense reward would make ending the episode a loss."""


@dataclass
class RewardSettings:
    """The reward the policy is trained on: its kind, its weights and threshold, and the logit it comes from.

    The threshold's anchors are the demos' own states (``Demonstrations.level_anchors``).
    """

    kind: str | None = field(default=None, metadata=_flat("reward"))
    """Reward the policy is trained on: ``f`` (AIRL's), ``g``, ``f_neg``: ``f`` with ``g`` mapped through
    ``log σ`` (monotone, never positive), so that the ``g`` part never pays the policy for staying near
    the demos' states instead of ending the episode at success; or ``f_neg_level``: ``f_neg`` plus
    ``level_weight·h(s')``, which pays staying at a high potential in episodes that run the whole horizon;
    or ``f_neg_top``: the level paid only above the threshold ``level_from`` sets near success, so that
    hovering at intermediate progress earns none (docs/method.md, "Reward net"); or ``env``, the env's own
    reward (methods ``dense`` and ``sparse``, and only they). Default: the env's (``f_neg_top`` on both);
    methods ``dense`` and ``sparse`` always ``env``, whatever is set, so that one grid can set the reward
    of every other method."""
    level_weight: float | None = None
    """``w`` of ``f_neg_level = log σ(g) + γĥ' − ĥ + w·ĥ'`` and of ``f_neg_top``: how much the potential's
    level, the progress reached, pays per step; stored with the net (default: the env's, 0.25 on both)."""
    level_from: float | None = None
    """Where ``f_neg_top`` starts paying the level, in [0, 1): the fraction of the way from the mean
    potential of the demos' first states to that of the successful demos' last states, under the current
    ``h`` (no labels: AIRL's nets get it too); default: the env's, 0.8 on both."""
    policy_rate: float = field(default=1.0, metadata=_flat("policy_reward_rate"))
    """How far the reward the policy is trained on moves toward the discriminator's after each round: 1
    (AIRL's) trains the policy on the current reward net; below 1 on a Polyak average of its history
    (time constant about ``update_every / rate`` env steps), so the policy answers the average
    discriminator instead of chasing the latest one. The saved ``reward.safetensors`` is the trainer's."""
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
    keep_terminal_potential: bool = False
    """Compute ``f`` as if no transition were terminal: the potential of the state an episode terminates
    in is kept (``f = g + γh(s') − h(s)`` on the last step too) instead of zeroed. With
    ``terminate_on_success`` (the envs here end episodes no other way), ending at success then keeps the
    progress reached instead of paying back ``h``; the demos' ends are not terminal either."""


@dataclass
class RoundSettings:
    """PHIRL's rounds: when the discriminator and the shaping step, and on which policy samples."""

    update_every: int | None = None
    """SAC: env steps between PHIRL rounds."""
    policy_window: int | None = None
    """SAC: recent replay rows (each holds ``n_envs`` transitions) a round's policy set is drawn from
    (recent, so that their actions are close to the current policy's)."""


@dataclass
class DemoSettings:
    """How SAC uses the demos besides the reward: the replay buffer, the clone, the BC term, the warm-up."""

    in_replay: bool = field(default=True, metadata=_flat("expert_in_replay"))
    """SAC: put the demonstration transitions into the replay buffer too (as in DAC); their rewards are
    computed at sample time like every other transition."""
    batch_fraction: float | None = field(default=None, metadata=_flat("demo_batch_fraction"))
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
    bc_q_scale: bool = False
    """SAC with ``bc_weight``: weight the BC term per unit of the critic's mean ``|Q(s, π(s))|`` on the
    demo batch (TD3+BC's normalisation, its ``α`` being ``1 / bc_weight``: 2.5 is a weight of 0.4), so
    that it keeps its weight against SAC's Q term as the learned reward's scale moves."""
    bc_std: float = 0.1
    """SAC with ``bc_steps``, and BC alone: the std (before the tanh) the clone's policy is fitted to, with
    which the cloned actor explores. 0.1 is about what SAC's default target entropy of ``-dim(A)`` asks
    for (a Gaussian's entropy is ``-1`` per dimension at ``σ ≈ 0.09``)."""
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
    shape_warmup: int | None = None
    """PHIRL: shaping steps on the annotated demos before training starts (their states first set the
    observation normaliser), so the policy's first rewards already follow progress, and ``bc_keep`` can
    rank the demos; 0: none. Default: the env's (PointLift 0, Lift 200); 0 for every other method (BC
    alone warms a reward up only to rank its demos, ``bc_keep``)."""


@dataclass
class OnlineSettings:
    """PHIRL's optional online step: the policy's own episodes, labelled, join the annotated demos."""

    every: int | None = field(default=None, metadata=_flat("online_every"))
    """Every this many env steps the policy plays ``online_rollouts`` episodes in a separate env,
    simulated annotators label them from the env's oracle progress, and they join the annotated demos; 0:
    off. AIRL, with nothing to annotate for, resolves it to 0 (its ``config.json`` says so), so one grid
    can set it for every method."""
    rollouts: int = field(default=1, metadata=_flat("online_rollouts"))
    """Episodes annotated at each online step."""
    demos: list[list[str]] = field(default_factory=list, metadata=_flat("online_demos"))
    """Labelled policy rollouts from people, as ``[dataset, annotations]`` pairs of files (``phirl
    rollouts`` writes the dataset; ``phirl annotate``, or a person with ``phirl label``, the annotations).
    Their annotated demos join the trainer's as online demos (at most half of each shaping step), on a
    fresh run and on every resume; a resume may add pairs (``phirl train --resume --online-demos D A``),
    which ``config.json`` then keeps. AIRL, which has no progress shaping, refuses them."""


@dataclass
class LoopSettings:
    """How the training loop runs: its envs, its update schedule, checkpoints and threads."""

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
    normalize_reward: bool = True
    """PPO: divide relabelled rewards by their running std."""
    checkpoint_every: int = 10_000
    """Env steps between checkpoints (0: none)."""
    torch_threads: int = 1
    """Threads of torch (small policy nets run fastest single-threaded)."""


@dataclass
class EvalSettings:
    """The evaluations of the deterministic policy during and at the end of training."""

    every: int | None = field(default=None, metadata=_flat("eval_every"))
    """Every this many env steps (and at the end), evaluate the current deterministic policy on
    ``eval_episodes`` episodes of a separate env (fixed seed) and append the result to ``eval_curve.csv``;
    the best policy so far is kept as ``policy_best.zip`` (``policy.zip`` is the final one). 0: only at
    the end."""
    episodes: int | None = field(default=None, metadata=_flat("eval_episodes"))
    """Episodes of each evaluation."""


#: The groups, by their name in a run config.
GROUPS: dict[str, type] = {
    "data": DataSettings,
    "episodes": EpisodeSettings,
    "reward": RewardSettings,
    "rounds": RoundSettings,
    "demos": DemoSettings,
    "online": OnlineSettings,
    "loop": LoopSettings,
    "eval": EvalSettings,
}


@dataclass(frozen=True)
class Setting:
    """One grouped setting: its flat name, its group, its name in the group, its type and its field."""

    name: str
    group: str
    local: str
    hint: Any
    field: dataclasses.Field[Any]

    @property
    def path(self) -> str:
        """``group.local``, e.g. ``online.every``."""
        return f"{self.group}.{self.local}"


@functools.cache
def settings() -> dict[str, Setting]:
    """Every grouped setting by its flat name, group by group."""
    out = {}
    for group, cls in GROUPS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            name = f.metadata.get("flat", f.name)
            out[name] = Setting(name, group, f.name, hints[f.name], f)
    return out


def nest(data: Mapping[str, Any]) -> dict[str, Any]:
    """A run config's fields in groups, from grouped tables, flat names or both (flat names win).

    ``reward`` is the group when its value is a table, else the flat name of ``reward.kind``. Values are
    not checked here, only names: the top-level names and tables pass through.

    Raises:
        ConfigError: A name that is no setting, or a group that is not a table, naming it.
    """
    out: dict[str, Any] = {}
    tables: dict[str, Any] = {}
    unknown = []
    for key, value in data.items():
        if key in GROUPS and (key != "reward" or isinstance(value, Mapping)):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{key}: expected a table of {key} settings, got {value!r}")
            names = {s.local: s.name for s in settings().values() if s.group == key}
            unknown += [f"{key}.{local}" for local in value if local not in names]
            tables.update({names[local]: v for local, v in value.items() if local in names})
        elif key in TOP_LEVEL or key in TABLES:
            out[key] = value
        elif key not in settings():
            unknown.append(key)
    if unknown:
        raise ConfigError(f"unknown RunConfig field(s): {', '.join(sorted(unknown))}")
    flat = {
        k: v for k, v in data.items() if k in settings() and not (k == "reward" and isinstance(v, Mapping))
    }
    for name, value in {**tables, **flat}.items():
        setting = settings()[name]
        out.setdefault(setting.group, {})[setting.local] = value
    return out


def flatten(nested: Mapping[str, Any]) -> dict[str, Any]:
    """A run config by flat names, from its grouped form (``dataclasses.asdict``, :func:`nest`) or flat.

    Names are not checked: what is neither a group's table nor a grouped setting passes through.
    """
    tables = {key for key, value in nested.items() if key in GROUPS and isinstance(value, Mapping)}
    out = {key: value for key, value in nested.items() if key not in tables}
    for setting in settings().values():
        if setting.group in tables and setting.local in nested[setting.group]:
            out[setting.name] = nested[setting.group][setting.local]
    return out


def merged(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``, tables merged into tables key by key; any other value replaces.

    ``{"policy_kwargs": {"n_critics": 5}}`` over a preset's ``policy_kwargs`` keeps its ``net_arch``.
    """
    out = dict(base)
    for key, value in over.items():
        below = out.get(key)
        is_table = isinstance(value, Mapping) and isinstance(below, Mapping)
        out[key] = merged(below, value) if is_table else value
    return out


__all__ = [
    "GROUPS",
    "TABLES",
    "TOP_LEVEL",
    "DataSettings",
    "DemoSettings",
    "EpisodeSettings",
    "EvalSettings",
    "LoopSettings",
    "OnlineSettings",
    "RewardSettings",
    "RoundSettings",
    "Setting",
    "flatten",
    "merged",
    "nest",
    "settings",
]
