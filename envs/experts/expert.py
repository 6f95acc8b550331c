"""The expert and the episode runner: `TASK_OVERRIDES` (per-task programs), `Expert` (a program
run one action per step, its arm actions rate-limited), `expert_for(env)` and
`run_expert_episode`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from envs.experts.motion import servo
from envs.experts.programs import program_from_goal
from envs.experts.scene import GRIP_OPEN, Action, Program, Scene, yaw_of

SETTLE_AFTER_DONE = 15  # steps an episode goes on after the expert's program ends (objects settle)
MAX_ACTION_STEP = 0.25  # largest change of an arm action component from one step to the next


# ----------------------------------------------------------------------------------------------
# expert + episode runner
# ----------------------------------------------------------------------------------------------

TASK_OVERRIDES: dict[str, Callable[[Scene], Program]] = {}


class Expert:
    """A scripted expert for one task: `reset(env)` at the start of each episode, then `act(env)`
    once per step. `done` turns True when its program has finished (or given up)."""

    def __init__(self, task_name: str, program: Callable[[Scene], Program]):
        self.task_name = task_name
        self._program = program
        self._gen: Iterator[Action] | None = None
        self.scene: Scene | None = None
        self.done = False
        self.outcome: Any = None
        self._last: Action | None = None

    def reset(self, env) -> None:
        self.scene = Scene(env)
        self._gen = self._program(self.scene)
        self.done = False
        self.outcome = None
        self._last = np.zeros(7)

    def act(self, obs_or_env=None) -> Action:
        if self._gen is None:
            raise RuntimeError("Expert.act before Expert.reset(env)")
        a = None
        if not self.done:
            try:
                a = np.asarray(next(self._gen), dtype=np.float64)
            except StopIteration as stop:
                self.done = True
                self.outcome = stop.value
        if a is None:
            s = self.scene
            a = servo(s, s.eef(), yaw_of(s.eef_rot()), GRIP_OPEN, vmax=0.2)
        # Rate-limit the arm part: smooth demos, and no jerk to shake a rim-held object loose.
        if self._last is not None:
            a[:6] = self._last[:6] + np.clip(a[:6] - self._last[:6], -MAX_ACTION_STEP, MAX_ACTION_STEP)
        self._last = a
        return a


def expert_for(env) -> Expert:
    """The expert for the env's task: a per-task override, else composed from its goal predicates."""
    name = env.spec.name
    if name in TASK_OVERRIDES:
        return Expert(name, TASK_OVERRIDES[name])
    goal = [tuple(p) for p in env.goal_predicates]
    return Expert(name, lambda s: program_from_goal(s, goal))


def run_expert_episode(
    env, init_state, eaug=None, seed=None, record=True, max_steps=None, stop_on_success=False, placement=None
):
    """One expert episode from an official initial state (an index) or, with `placement` (a
    seed), a fresh placement (envs/placements.py), optionally E_aug-perturbed. Returns
    (observations, actions, success, info): observations[t] is what the expert saw before
    actions[t]; success is LIBERO's check, ever true within the horizon."""
    kwargs = {}
    if placement is not None:
        kwargs["placement"] = placement
    if eaug is not None:
        kwargs["eaug"] = eaug
    if seed is not None:
        kwargs["seed"] = seed
    obs = env.reset(init_state=init_state, **kwargs)
    expert = expert_for(env)
    expert.reset(env)
    horizon = max_steps or env.spec.horizon
    observations, actions = [], []
    success, step_info = False, {}
    steps = 0
    settle = 0
    for steps in range(1, horizon + 1):
        a = expert.act(env)
        if expert.done:
            # what was just released may still be settling into place: watch a little longer
            settle += 1
            if settle > SETTLE_AFTER_DONE:
                steps -= 1
                break
        if record:
            observations.append(obs)
            actions.append(a)
        obs, done, step_info = env.step(a)
        success = success or bool(step_info.get("success", False))
        if done or (stop_on_success and success):
            break
    info = {
        "steps": steps,
        "expert_outcome": expert.outcome,
        "expert_finished": expert.done,
        "expert_events": list(expert.scene.events),
        "task": env.spec.name,
        **{k: v for k, v in step_info.items() if k != "success"},
    }
    return observations, np.asarray(actions, dtype=np.float64).reshape(-1, 7), success, info
