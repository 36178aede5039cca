"""Scripted teleoperators of graded skill for Lift and PointLift.

A :class:`ScriptedOperator` drives either environment the way a human teleoperator would: it reads the
task state (gripper and object positions, grasp, success) from ``env.unwrapped.task_state()`` and emits
a position-delta action plus a gripper command. It works through the stages a person does:

1. **approach**: move to the hover point above the object, first aiming at a point off by an
   *overshoot*, then correcting toward the true point;
2. **descend** to the grasp point (the aim may carry a lateral error);
3. **close** the gripper and wait until the fingers stop moving;
4. **lift** toward ``lift_height`` above the grasp point and **hold** there. The operator is
   :attr:`~ScriptedOperator.done` once the success condition has held for ``done_after`` consecutive
   steps, so a recording stops a few steps after success.

Skill (``"better"``, ``"okay"``, ``"worse"``, see :data:`SKILL_PROFILES`) sets a per-episode speed, white
and slowly drifting (Ornstein-Uhlenbeck) action noise, random hesitation pauses, the overshoot, the
chance that a grasp attempt is aimed off by enough to miss, the chance that the object slips during the
lift (the operator loosens the grip by mistake) and the number of attempts before the operator gives up.
After a missed grasp or a drop the operator opens the gripper, rises to the hover point and tries again
(a *correction*) while attempts remain. Each operator also has a *persona* drawn once from its
constructor seed (speed and hesitation factors within +-10-25 %), so two operators of the same skill
differ like two people do; :meth:`ScriptedOperator.reset` draws the episode's randomness.

Failure kinds (:attr:`ScriptedOperator.failure` after an episode; ``None`` on success):

- ``"missed_grasp"``: the last attempt closed the gripper without holding the object; the operator
  opens it and gives up (:attr:`~ScriptedOperator.gave_up` turns true a few steps later).
- ``"dropped"``: the object slipped out of the gripper during the last attempt's lift; gives up.
- ``"timeout"``: the horizon was reached before success (set by :func:`run_episode` through
  :meth:`ScriptedOperator.mark_timeout`: the operator does not see the env's clock).

Measured success rates (``python -m phirl_gym.data.operators --env ENV --episodes N``: persona seed 0,
episode seeds 0..N-1; success = the success condition holds at the end of the episode; failures by kind
missed_grasp / dropped / timeout; mean episode length in steps, of all and of successful episodes):

=========  ===========================================  ===========================================
skill      PointLift (N = 400, horizon 50)              Lift (N = 40, horizon 300)
=========  ===========================================  ===========================================
better     1.000; failures 0 / 0 / 0; 14.9 steps        1.000; failures 0 / 0 / 0; 42.5 steps
okay       0.698; failures 79 / 27 / 15; 32.6 (27.5)    0.775; failures 6 / 3 / 0; 127.1 (115.9)
worse      0.335; failures 155 / 47 / 64; 38.6 (32.7)   0.400; failures 13 / 5 / 6; 217.8 (196.4)
=========  ===========================================  ===========================================

A proficient Lift episode lifts the cube after about 35 steps (1.75 s at 20 Hz) and ends 7 steps after
success (a whole ph collection averages 42.6 steps per demo). Timeouts are the rarest
failure on Lift (horizon 300 is generous) and common for the worse operator on PointLift (horizon 50).
Besides the planned misses and slips, physics adds a few of its own on Lift (a cube knocked by a bad
attempt, a grasp lost while lifting); those count under the same kinds.

Example:
    >>> import gymnasium as gym
    >>> import phirl_gym  # registers the environments
    >>> env = gym.make("phirl_gym/PointLift-v0")
    >>> result = run_episode(env, ScriptedOperator("pointlift", "better", seed=0), seed=0)
    >>> result["success"]
    True
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from phirl_gym.envs import ENV_IDS
from phirl_gym.errors import ConfigError

if TYPE_CHECKING:
    from phirl_gym.envs import TaskState

EnvKind = Literal["lift", "pointlift"]
Skill = Literal["better", "okay", "worse"]
ENV_KINDS: tuple[EnvKind, ...] = ("lift", "pointlift")
SKILLS: tuple[Skill, ...] = ("better", "okay", "worse")
FAILURE_KINDS: tuple[str, ...] = ("missed_grasp", "dropped", "timeout")


@dataclass(frozen=True)
class EnvGeometry:
    """How an environment's actions and distances relate; one instance per env kind.

    Attributes:
        action_dim: Length of the action vector (Lift 7 = OSC_POSE delta + gripper; PointLift 4).
        grip_index: Index of the gripper command in the action (-1 opens, +1 closes).
        unit: Displacement commanded by a position action of 1 (OSC_POSE's ``output_max`` on Lift, the
            action step on PointLift).
        hover: Height above the object of the approach point.
        grasp_z: Height of the grasp point relative to the object centre.
        reach_tol: Distance to the approach point at which the operator starts descending.
        grasp_tol: Distance to the grasp point at which the operator closes the gripper.
        aim_std: Lateral aim error (std per axis) of a good grasp attempt, before the skill's factor.
        miss_offset: Range of the lateral aim error of an attempt that misses.
        miss_spread: Half-width (radians) of the spread of the miss direction around the x axis (either
            sign): Lift's fingers close along y, so a miss is a depth misjudgement along x; ``pi``
            spreads misses in every direction.
        lift_height: Height above the grasp point the operator lifts to and holds.
        close_steps: Range of the minimum wait with the gripper closing (sampled per attempt); the
            operator waits longer until the fingers stop moving.
        close_max: Steps after which the operator stops waiting for the fingers to settle.
        open_steps: Steps the operator waits for the gripper to open after a miss or a drop.
        done_after: Consecutive success steps after which the operator is done.
        descend_steps: Steps of descent after which the operator closes anyway (e.g. blocked).
        lift_steps: Steps of lifting after which the operator holds wherever it is.
        hold_patience: Steps of holding without success after which the operator counts a drop.
        slip_steps: Range of the lift step at which a planned slip happens.
        overshoot: Overshoot of the approach of an operator whose skill factor is 1.
        noise_scale: Multiple of the skill's action noise and drift (PointLift has no controller that
            smooths commands, so the same noise moves it further).
        pause_scale: Multiple of the skill's hesitation lengths.
    """

    action_dim: int
    grip_index: int
    unit: float
    hover: float
    grasp_z: float
    reach_tol: float
    grasp_tol: float
    aim_std: float
    miss_offset: tuple[float, float]
    miss_spread: float
    lift_height: float
    close_steps: tuple[int, int]
    close_max: int
    open_steps: int
    done_after: int
    descend_steps: int
    lift_steps: int
    hold_patience: int
    slip_steps: tuple[int, int]
    overshoot: float
    noise_scale: float = 1.0
    pause_scale: float = 1.0


GEOMETRY: dict[EnvKind, EnvGeometry] = {
    # Panda under robosuite's default OSC_POSE: an action of 1 commands 5 cm; the arm covers about
    # 1.3 cm per 20 Hz step at full speed. The cube is 4-4.4 cm wide, the fingers open to 8 cm, and
    # success (cube 4 cm above the table top) is about 2 cm above its resting height.
    "lift": EnvGeometry(
        action_dim=7,
        grip_index=6,
        unit=0.05,
        hover=0.06,
        grasp_z=-0.002,
        reach_tol=0.02,
        grasp_tol=0.012,
        aim_std=0.003,
        miss_offset=(0.035, 0.05),
        miss_spread=0.4,
        lift_height=0.07,
        close_steps=(4, 8),
        close_max=20,
        open_steps=6,
        done_after=8,
        descend_steps=40,
        lift_steps=40,
        hold_patience=25,
        slip_steps=(2, 7),
        overshoot=0.04,
        pause_scale=1.5,
    ),
    # PointLift: action step 0.1, grasp radius 0.1, success 0.2 above the table, grip 2 steps to close.
    "pointlift": EnvGeometry(
        action_dim=4,
        grip_index=3,
        unit=0.1,
        hover=0.12,
        grasp_z=0.0,
        reach_tol=0.06,
        grasp_tol=0.04,
        aim_std=0.01,
        miss_offset=(0.14, 0.2),
        miss_spread=float(np.pi),
        lift_height=0.3,
        close_steps=(1, 2),
        close_max=5,
        open_steps=1,
        done_after=3,
        descend_steps=10,
        lift_steps=10,
        hold_patience=6,
        slip_steps=(1, 3),
        overshoot=0.12,
        noise_scale=0.5,
        pause_scale=0.5,
    ),
}


@dataclass(frozen=True)
class SkillProfile:
    """How a teleoperator of one skill level behaves.

    Attributes:
        speed: Range of the per-episode speed cap (fraction of the full action), sampled uniformly.
        noise: Std of the white noise added to every position action (action units).
        drift: Std of the stationary Ornstein-Uhlenbeck drift added to position actions (action units).
        hesitation_prob: Chance per step (while moving to the object) of starting a pause.
        hesitation_steps: Range of a pause's length in steps (times the env's ``pause_scale``).
        overshoot: Overshoot of the approach, as a multiple of the env's ``overshoot``, sampled
            uniformly in ``[0, overshoot]`` per attempt.
        aim_factor: Multiple of the env's ``aim_std`` for a good grasp attempt.
        miss_prob: Chance that a grasp attempt is aimed off by ``miss_offset`` (and misses).
        drop_prob: Chance per lift that the object slips out.
        attempts: Grasp attempts before the operator gives up.
    """

    speed: tuple[float, float]
    noise: float
    drift: float
    hesitation_prob: float
    hesitation_steps: tuple[int, int]
    overshoot: float
    aim_factor: float
    miss_prob: float
    drop_prob: float
    attempts: int


SKILL_PROFILES: dict[Skill, SkillProfile] = {
    "better": SkillProfile(
        speed=(0.9, 1.0),
        noise=0.05,
        drift=0.03,
        hesitation_prob=0.01,
        hesitation_steps=(1, 3),
        overshoot=0.2,
        aim_factor=1.0,
        miss_prob=0.0,
        drop_prob=0.0,
        attempts=3,
    ),
    "okay": SkillProfile(
        speed=(0.5, 0.85),
        noise=0.15,
        drift=0.1,
        hesitation_prob=0.04,
        hesitation_steps=(2, 10),
        overshoot=0.6,
        aim_factor=1.5,
        miss_prob=0.5,
        drop_prob=0.35,
        attempts=3,
    ),
    "worse": SkillProfile(
        speed=(0.3, 0.7),
        noise=0.3,
        drift=0.2,
        hesitation_prob=0.08,
        hesitation_steps=(3, 15),
        overshoot=1.0,
        aim_factor=2.0,
        miss_prob=0.6,
        drop_prob=0.5,
        attempts=2,
    ),
}

_Phase = Literal["approach", "descend", "close", "lift", "hold", "recover", "idle"]


class ScriptedOperator:
    """A scripted teleoperator of one skill level for one env kind.

    Call :meth:`reset` after every ``env.reset`` and :meth:`act` with the current task state each step;
    stop when :attr:`done` (success held) or :attr:`gave_up` is true, or at the horizon.

    Args:
        env_kind: ``"lift"`` (7-D OSC_POSE delta actions ``[dx, dy, dz, 0, 0, 0, grip]``) or
            ``"pointlift"`` (4-D ``[dx, dy, dz, grip]``); grip -1 opens, +1 closes.
        skill: ``"better"``, ``"okay"`` or ``"worse"`` (see :data:`SKILL_PROFILES`).
        seed: Seed of the operator's persona and of its episodes until :meth:`reset` gets a seed.

    Attributes:
        failure: Failure kind of the episode so far (see the module docstring), or None.
        done: True once success has held for the env's ``done_after`` steps.
        gave_up: True once the operator has given up and released the object.
        misses: Missed grasps in this episode.
        drops: Drops in this episode.
        pauses: Hesitation pauses in this episode.

    Raises:
        ConfigError: Unknown ``env_kind`` or ``skill``.
    """

    def __init__(self, env_kind: EnvKind, skill: Skill, seed: int = 0) -> None:
        if env_kind not in GEOMETRY:
            raise ConfigError(f"env_kind: {env_kind!r} is not one of {list(ENV_KINDS)}")
        if skill not in SKILL_PROFILES:
            raise ConfigError(f"skill: {skill!r} is not one of {list(SKILLS)}")
        self.env_kind: EnvKind = env_kind
        self.skill: Skill = skill
        self.geometry = GEOMETRY[env_kind]
        self.profile = SKILL_PROFILES[skill]
        persona = np.random.default_rng([int(seed), 0x5EED])
        #: Persona: multiplies the episode's speed cap and the hesitation probability.
        self.speed_factor = float(persona.uniform(0.9, 1.1))
        self.hesitation_factor = float(persona.uniform(0.75, 1.25))
        self._rng = np.random.default_rng(seed)
        self.reset()

    # -- episode bookkeeping -------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (call right after ``env.reset``).

        Args:
            seed: If given, reseed the episode's generator (the episode is then reproducible).
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        lo, hi = self.profile.speed
        self.speed = min(1.0, float(self._rng.uniform(lo, hi)) * self.speed_factor)
        self.attempts_left = self.profile.attempts
        self.failure: str | None = None
        self.gave_up = False
        self.done = False
        self.steps = 0
        self.pauses = 0
        self.misses = 0
        self.drops = 0
        self._success_streak = 0
        self._idle_steps = 0
        self._drift = np.zeros(3)
        self._pause_left = 0
        self._grip = -1.0
        self._lift_from = np.zeros(3)
        self._start_attempt()

    def mark_timeout(self) -> None:
        """Record that the episode ran out of time without success (failure kind ``"timeout"``)."""
        if self.failure is None:
            self.failure = "timeout"

    @property
    def phase(self) -> str:
        """The current stage: approach, descend, close, lift, hold, recover or idle (gave up or done)."""
        return self._phase

    def _start_attempt(self) -> None:
        geo, prof, rng = self.geometry, self.profile, self._rng
        self._phase: _Phase = "approach"
        self._phase_steps = 0
        self._grasped_seen = 0
        self._settled = 0
        self._last_closed = -1.0
        if rng.random() < prof.miss_prob:
            angle = rng.uniform(-geo.miss_spread, geo.miss_spread) + np.pi * rng.integers(2)
            radius = rng.uniform(*geo.miss_offset)
            self._aim = np.array([radius * np.cos(angle), radius * np.sin(angle), 0.0])
        else:
            self._aim = np.append(rng.normal(0.0, geo.aim_std * prof.aim_factor, 2), 0.0)
        direction = rng.normal(size=3)
        direction[2] *= 0.3
        direction /= np.linalg.norm(direction) + 1e-12
        self._overshoot = direction * geo.overshoot * rng.uniform(0.0, prof.overshoot)
        self._corrected = False
        slip = rng.random() < prof.drop_prob
        self._slip_step = int(rng.integers(geo.slip_steps[0], geo.slip_steps[1] + 1)) if slip else None
        self._close_wait = int(rng.integers(geo.close_steps[0], geo.close_steps[1] + 1))

    def _set_phase(self, phase: _Phase) -> None:
        self._phase = phase
        self._phase_steps = 0

    def _fail_attempt(self, kind: str) -> None:
        """A grasp missed or the object dropped: open, then retry if attempts remain, else give up."""
        if kind == "missed_grasp":
            self.misses += 1
        else:
            self.drops += 1
        self.attempts_left -= 1
        self._grip = -1.0
        if self.attempts_left > 0:
            self._start_attempt()
            self._set_phase("recover")
        else:
            self.failure = kind
            self._set_phase("idle")

    # -- control -------------------------------------------------------------------------------------

    def _move(self, target: np.ndarray, eef: np.ndarray) -> np.ndarray:
        command = (target - eef) / self.geometry.unit
        norm = float(np.linalg.norm(command))
        if norm > self.speed:
            command *= self.speed / norm
        return command

    def act(self, task_state: TaskState) -> np.ndarray:
        """The next action for the current task state.

        Args:
            task_state: ``env.unwrapped.task_state()`` of the state the action is taken in.

        Returns:
            A float32 action of the env kind's length, within [-1, 1].
        """
        geo = self.geometry
        self.steps += 1
        self._phase_steps += 1
        eef = np.asarray(task_state.eef_pos, dtype=np.float64)
        obj = np.asarray(task_state.object_pos, dtype=np.float64)
        self._success_streak = self._success_streak + 1 if task_state.success else 0
        motion = self._stage_motion(task_state, eef, obj)
        if self._phase in ("approach", "descend", "recover", "lift"):
            motion = self._noisy(motion)
        motion = self._hesitate(motion)
        action = np.zeros(geo.action_dim, dtype=np.float32)
        action[:3] = np.clip(motion, -1.0, 1.0)
        action[geo.grip_index] = self._grip
        return action

    def _stage_motion(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """Advance the current stage by one step and return its motion command (before noise)."""
        if self._phase in ("lift", "hold") and self._success_streak >= self.geometry.done_after:
            self.done = True
            self._set_phase("idle")
            return np.zeros(3)
        stage = {
            "recover": self._recover,
            "approach": self._approach,
            "descend": self._descend,
            "close": self._close,
            "lift": self._lift,
            "hold": self._hold,
            "idle": self._idle,
        }[self._phase]
        return stage(task_state, eef, obj)

    def _recover(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """Let the gripper open, then rise straight up to hover height and approach again."""
        geo = self.geometry
        self._grip = -1.0
        if self._phase_steps <= geo.open_steps:
            return np.zeros(3)
        target = eef.copy()
        target[2] = max(eef[2], obj[2] + geo.hover)
        motion = self._move(target, eef)
        if eef[2] >= obj[2] + geo.hover - geo.reach_tol:
            self._set_phase("approach")
        return motion

    def _approach(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """Move to the hover point, first to the overshot aim, then to the true one."""
        geo = self.geometry
        self._grip = -1.0
        hover_point = obj + self._aim + np.array([0.0, 0.0, geo.hover])
        target = hover_point if self._corrected else hover_point + self._overshoot
        motion = self._move(target, eef)
        if np.linalg.norm(target - eef) < geo.reach_tol:
            if self._corrected:
                self._set_phase("descend")
            else:
                self._corrected = True
        return motion

    def _descend(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """Move down to the (possibly mis-aimed) grasp point."""
        geo = self.geometry
        self._grip = -1.0
        grasp_point = obj + self._aim + np.array([0.0, 0.0, geo.grasp_z])
        motion = self._move(grasp_point, eef)
        if np.linalg.norm(grasp_point - eef) < geo.grasp_tol or self._phase_steps > geo.descend_steps:
            self._set_phase("close")
        return motion

    def _close(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """Close the gripper until the fingers settle, then lift or count a missed grasp."""
        geo = self.geometry
        self._grip = 1.0
        closed = float(task_state.gripper_closed_fraction)
        self._settled = self._settled + 1 if abs(closed - self._last_closed) < 0.01 else 0
        self._last_closed = closed
        self._grasped_seen = self._grasped_seen + 1 if task_state.grasped else 0
        settled = self._settled >= 2 or closed > 0.98
        if (settled and self._phase_steps >= self._close_wait) or self._phase_steps > geo.close_max:
            if task_state.grasped and self._grasped_seen >= 2:
                self._lift_from = eef.copy()
                self._set_phase("lift")
            else:
                self._fail_attempt("missed_grasp")
        return np.zeros(3)

    def _lift_point(self) -> np.ndarray:
        """The point ``lift_height`` above where the grasp was made."""
        return self._lift_from + np.array([0.0, 0.0, self.geometry.lift_height])

    def _lift(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """Rise toward the lift point, unless the (planned or physical) slip drops the object."""
        geo = self.geometry
        self._grip = 1.0
        motion = self._move(self._lift_point(), eef)
        risen = (eef[2] - self._lift_from[2]) / geo.lift_height
        slipped = self._slip_step is not None and self._phase_steps >= self._slip_step
        lost = not task_state.grasped and not task_state.success and self._phase_steps > 3
        if slipped or lost:
            self._fail_attempt("dropped")
        elif risen > 0.9 or self._phase_steps > geo.lift_steps:
            self._set_phase("hold")
        return motion

    def _hold(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """Hold at the lift point; losing the object or running out of patience counts as a drop."""
        self._grip = 1.0
        motion = self._move(self._lift_point(), eef)
        lost = not task_state.grasped and not task_state.success
        if lost or self._phase_steps > self.geometry.hold_patience:
            self._fail_attempt("dropped")
        return motion

    def _idle(self, task_state: TaskState, eef: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """After giving up, let the release play out, then stop; after success, do nothing."""
        if self.failure is not None:
            self._grip = -1.0
            self._idle_steps += 1
            if self._idle_steps > self.geometry.open_steps:
                self.gave_up = True
        return np.zeros(3)

    def _hesitate(self, motion: np.ndarray) -> np.ndarray:
        """Hold still while a hesitation pause lasts, or start one at random while moving."""
        geo, prof, rng = self.geometry, self.profile, self._rng
        if self._pause_left > 0:
            self._pause_left -= 1
            return np.zeros(3)
        if (
            self._phase in ("approach", "descend", "recover")
            and rng.random() < prof.hesitation_prob * self.hesitation_factor
        ):
            lo, hi = (max(1, round(n * geo.pause_scale)) for n in prof.hesitation_steps)
            self._pause_left = int(rng.integers(lo, hi + 1)) - 1
            self.pauses += 1
            return np.zeros(3)
        return motion

    def _noisy(self, motion: np.ndarray) -> np.ndarray:
        prof, rng, scale = self.profile, self._rng, self.geometry.noise_scale
        # Stationary OU drift with std prof.drift and a correlation time of about 10 steps.
        theta = 0.1
        innovation = scale * prof.drift * np.sqrt(2 * theta - theta**2) * rng.normal(size=3)
        self._drift = (1 - theta) * self._drift + innovation
        return motion + self._drift + rng.normal(0.0, scale * prof.noise, 3)


# -- episodes and measurement ------------------------------------------------------------------------


def run_episode(
    env: Any,
    operator: ScriptedOperator,
    seed: int,
    operator_seed: int | None = None,
    horizon: int | None = None,
    on_step: Callable[[np.ndarray | None, float | None, dict[str, Any] | None], None] | None = None,
) -> dict[str, Any]:
    """Run one episode of ``operator`` in ``env``; the loop data collection records.

    Each step asks the operator for an action; when the operator is done (success held) or gave up,
    the episode ends *before* that action, so the last recorded state is the one the operator judged.
    Otherwise the action is applied, up to ``horizon`` steps.

    Args:
        env: A phirl_gym env (``gymnasium.make("phirl_gym/Lift-v0")`` or PointLift).
        operator: The operator; reset with ``operator_seed``.
        seed: Seed of the env reset.
        operator_seed: Seed of the operator's episode; default ``seed``.
        horizon: Step limit; default the env's own ``horizon``.
        on_step: Optional callback ``on_step(action, reward, info)``, called once right after the reset
            with ``(None, None, None)`` and after every applied action (the recorder of
            :mod:`phirl_gym.data.collect` reads the env's state and observation in it).

    Returns:
        ``success`` (the success condition holds at the end), ``failure`` (kind or None), ``steps``
        (actions applied), ``first_success`` (step index after which success first held, or None),
        ``misses``, ``drops``, ``pauses``.
    """
    env.reset(seed=seed)
    operator.reset(seed=seed if operator_seed is None else operator_seed)
    limit = int(horizon if horizon is not None else getattr(env.unwrapped, "horizon", 300))
    state = env.unwrapped.task_state()
    if on_step is not None:
        on_step(None, None, None)
    first_success: int | None = None
    steps = 0
    while steps < limit:
        action = operator.act(state)
        if operator.done or operator.gave_up:
            break
        _, reward, _, _, info = env.step(action)
        steps += 1
        state = env.unwrapped.task_state()
        if on_step is not None:
            on_step(action, reward, info)
        if state.success and first_success is None:
            first_success = steps
    success = bool(state.success)
    if not success:
        operator.mark_timeout()
    return {
        "success": success,
        "failure": None if success else operator.failure,
        "steps": steps,
        "first_success": first_success,
        "misses": operator.misses,
        "drops": operator.drops,
        "pauses": operator.pauses,
    }


def measure(
    env_kind: EnvKind, episodes: int, skills: Sequence[Skill] = SKILLS, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Success rate and failure counts per skill over ``episodes`` episodes each.

    Args:
        env_kind: ``"lift"`` or ``"pointlift"``.
        episodes: Episodes per skill.
        skills: Skills to measure.
        seed: Persona seed of the operators; episode ``i`` uses seed ``seed + i``.

    Returns:
        Per skill: ``success_rate``, ``failures`` (count per kind), ``mean_steps`` and
        ``mean_steps_success`` (None without successes), ``mean_steps_after_success``.
    """
    import gymnasium as gym

    import phirl_gym  # noqa: F401 - registers the environments

    env = gym.make(ENV_IDS[env_kind])
    results: dict[str, dict[str, Any]] = {}
    try:
        for skill in skills:
            operator = ScriptedOperator(env_kind, skill, seed)
            runs = [run_episode(env, operator, seed + i) for i in range(episodes)]
            wins = [r for r in runs if r["success"]]
            results[skill] = {
                "success_rate": len(wins) / episodes,
                "failures": {kind: sum(r["failure"] == kind for r in runs) for kind in FAILURE_KINDS},
                "mean_steps": float(np.mean([r["steps"] for r in runs])),
                "mean_steps_success": float(np.mean([r["steps"] for r in wins])) if wins else None,
                "mean_steps_after_success": (
                    float(np.mean([r["steps"] - r["first_success"] for r in wins])) if wins else None
                ),
            }
    finally:
        env.close()
    return results


def _main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Measure scripted-operator success rates per skill.")
    parser.add_argument("--env", choices=ENV_KINDS, default="pointlift")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skills", nargs="+", choices=SKILLS, default=list(SKILLS))
    args = parser.parse_args(argv)
    for skill, row in measure(args.env, args.episodes, skills=args.skills, seed=args.seed).items():
        failures = " / ".join(str(row["failures"][k]) for k in FAILURE_KINDS)
        print(
            f"{args.env} {skill}: success {row['success_rate']:.3f} over {args.episodes}, "
            f"failures missed_grasp/dropped/timeout {failures}, mean steps {row['mean_steps']:.1f}, "
            f"successful {row['mean_steps_success']}, after success {row['mean_steps_after_success']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(_main())
