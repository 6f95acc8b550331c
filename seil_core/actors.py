"""Who acts in a rollout or an evaluation episode: a trained policy, or a reference actor.

An actor is anything with `reset(task)` at the start of an episode and `act(obs) -> (7,) action`
once per step (`seil_core.policy.PolicyRunner` is one). An `ActorSpec` names one in a picklable way,
so that a simulator worker can build it; the worker loads a checkpoint once and keeps it
(`actor_for`), keyed by path, EMA flag and the file's modification time (a retrained checkpoint
written to the same path is reloaded).

Reference actors, for checking the pipeline (they are not learned policies):
  - "expert": the scripted expert of `envs.experts`, which reads the simulator, not `obs`;
  - `ZeroActor`: all-zero actions (the arm holds still), an actor that always fails.

`resolve_policy` is the driver-side check before any worker starts: the checkpoint exists and
loads, and the policy knows the suite, the tasks and the observation mode it is asked to run on.
"""

from __future__ import annotations

import collections
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from seil_core.errors import PolicyError

EXPERT = "expert"  # `--policy expert`: the scripted expert as the actor
_CACHE_SIZE = 4  # checkpoints a worker keeps loaded (base + EMA of two rounds)


@runtime_checkable
class Actor(Protocol):
    def reset(self, task: int | str) -> None: ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


class ExpertActor:
    """The scripted expert as an actor. It reads object poses from the simulator, so it is built
    per env (`ExpertActor(env)`); `obs` is ignored."""

    def __init__(self, env):
        self.env = env
        self._expert = None

    def reset(self, task: int | str) -> None:
        from envs.experts import expert_for

        spec = self.env.spec
        if task not in (spec.index, spec.name):
            raise PolicyError(f"ExpertActor is bound to {spec.suite}/{spec.name}, asked for task {task!r}")
        self._expert = expert_for(self.env)
        self._expert.reset(self.env)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self._expert.act(self.env)


class ZeroActor:
    """All-zero actions: the arm holds still and the gripper neither opens nor closes."""

    def __init__(self, env=None):
        pass

    def reset(self, task: int | str) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.zeros(7)


@dataclass(frozen=True)
class ActorSpec:
    """A picklable description of the actor of an episode.

    `policy` is a checkpoint path or "expert"; `factory` (a top-level callable, `factory(env) ->
    Actor`) overrides it for custom actors. `mtime_ns` is the checkpoint's, so a rewritten file is
    reloaded by the workers."""

    policy: str
    ema: bool = False
    mtime_ns: int = 0
    factory: Callable[[Any], Actor] | None = None

    @property
    def source(self) -> str:
        """The store's `source` for this actor's episodes: expert, base or ema."""
        if self.factory is None and self.policy == EXPERT:
            return "expert"
        return "ema" if self.ema else "base"

    @property
    def label(self) -> str:
        if self.factory is not None:
            return getattr(self.factory, "__qualname__", repr(self.factory)) + (" (EMA)" if self.ema else "")
        return self.policy + (" (EMA)" if self.ema else "")


@dataclass(frozen=True)
class ResolvedPolicy:
    """What the driver learned about an actor before starting any worker."""

    spec: ActorSpec
    obs_mode: str  # the env's observation mode: the policy's own
    image_size: int  # camera size in rgb mode
    tasks: list  # envs.suites.TaskSpec of every task to run


def load_runner(path: str, ema: bool, mtime_ns: int):
    """The PolicyRunner of a checkpoint, loaded once per process (LRU of `_CACHE_SIZE`)."""
    key = (os.path.abspath(path), bool(ema), mtime_ns)
    if key in _RUNNERS:
        _RUNNERS.move_to_end(key)
        return _RUNNERS[key]
    try:
        from seil_core.policy import load_policy
    except ImportError as e:
        raise PolicyError(f"{path}: cannot load policies: seil_core.policy is not available ({e})") from None
    try:
        runner = load_policy(path, ema=ema, device="cpu")
    except PolicyError as e:  # its message names the file and what is wrong with it
        raise PolicyError(" ".join(str(e).split())) from None
    except Exception as e:
        raise PolicyError(f"{path}: not a loadable SEIL policy checkpoint ({type(e).__name__}: {e})") from None
    while len(_RUNNERS) >= _CACHE_SIZE:
        _RUNNERS.popitem(last=False)
    _RUNNERS[key] = runner
    return runner


_RUNNERS: collections.OrderedDict = collections.OrderedDict()


def actor_for(spec: ActorSpec, env) -> Actor:
    """Worker-side: the actor for one episode on `env` (checkpoints come from the process cache)."""
    if spec.factory is not None:
        return spec.factory(env)
    if spec.policy == EXPERT:
        return ExpertActor(env)
    return load_runner(spec.policy, spec.ema, spec.mtime_ns)


def env_obs_shapes(suite: str, obs_mode: str) -> dict[str, tuple[int, ...] | None]:
    """Per-step shape of each observation the env gives in `obs_mode` (None: camera images, whose
    size the env is built with and the policy resizes)."""
    from envs.libero_env import CAMERAS, object_states_size

    shapes: dict[str, tuple[int, ...] | None] = {"joint_states": (7,), "gripper_states": (2,), "ee_states": (6,)}
    if obs_mode == "state":
        shapes["object_states"] = (object_states_size(suite),)
    else:
        shapes.update({k: None for k in CAMERAS})
    return shapes


def resolve_policy(
    policy: str | Callable, suite: str, *, ema: bool = False, tasks=None, obs: str | None = None
) -> ResolvedPolicy:
    """Check an actor against the suite, tasks and observation mode it is to run on.

    `policy`: a checkpoint path, "expert", or a factory (`factory(env) -> Actor`, for custom
    actors). `tasks`: indices or names; None: every task of the suite the policy was trained on
    (every task for reference actors). `obs`: the env's observation mode; None: the policy's own
    (reference actors: 'state')."""
    from envs.libero_env import OBS_MODES
    from envs.suites import get_task, list_tasks

    suite_tasks = list_tasks(suite)  # also refuses an unknown suite
    requested = None if tasks is None else [get_task(suite, t) for t in tasks]
    if requested is not None:
        if not requested:
            raise PolicyError("no tasks given (pass task indices or names, or none for all)")
        dupes = sorted({s.name for s in requested if requested.count(s) > 1})
        if dupes:
            raise PolicyError(f"task given twice: {', '.join(dupes)}")
    if obs is not None and obs not in OBS_MODES:
        raise PolicyError(f"unknown observation mode {obs!r}; valid: {', '.join(OBS_MODES)}")
    if callable(policy) and not isinstance(policy, str):
        spec = ActorSpec(policy=getattr(policy, "__qualname__", "custom"), ema=ema, factory=policy)
        return ResolvedPolicy(spec, obs or "state", 128, requested or suite_tasks)
    policy = str(policy)
    if policy == EXPERT:
        if ema:
            raise PolicyError(
                "--ema needs a policy checkpoint: 'expert' is the scripted reference actor, which has no EMA copy"
            )
        return ResolvedPolicy(ActorSpec(EXPERT), obs or "state", 128, requested or suite_tasks)
    path = Path(policy)
    if not path.exists():
        raise PolicyError(
            f"{policy}: no such checkpoint (pass a checkpoint file written by `seil train`, "
            f"or 'expert' for the scripted reference actor)"
        )
    mtime_ns = path.stat().st_mtime_ns
    runner = load_runner(policy, ema, mtime_ns)
    where = f"{policy}{' (EMA)' if ema else ''}"
    known = list(getattr(runner, "task_names", None) or [])
    policy_suite = getattr(runner, "suite", None)
    if policy_suite is not None and policy_suite != suite:
        raise PolicyError(
            f"{where}: the policy was trained on {policy_suite}, not on {suite}; pass --suite {policy_suite}"
        )
    names = {s.name for s in suite_tasks}
    if not known or not names & set(known):
        shown = ", ".join(known[:5]) + (" ..." if len(known) > 5 else "")
        raise PolicyError(
            f"{where}: the policy knows none of the tasks of {suite} (it was trained on {shown or 'no named tasks'})"
        )
    if requested is None:
        requested = [s for s in suite_tasks if s.name in known]
    unknown = [s for s in requested if s.name not in known]
    if unknown:
        raise PolicyError(
            f"{where}: the policy was not trained on {', '.join(f'{s.index}: {s.name}' for s in unknown)}; "
            f"it knows these {suite} tasks: "
            f"{', '.join(f'{s.index}: {s.name}' for s in suite_tasks if s.name in known)}"
        )
    policy_obs = getattr(runner, "obs_mode", None)
    if policy_obs not in OBS_MODES:
        raise PolicyError(
            f"{where}: the policy's observation mode {policy_obs!r} is none the env has ({', '.join(OBS_MODES)})"
        )
    if obs is not None and obs != policy_obs:
        raise PolicyError(f"{where}: the policy reads {policy_obs!r} observations; the env was asked for {obs!r}")
    env_shapes = env_obs_shapes(suite, policy_obs)
    shapes = dict(getattr(runner, "obs_shapes", None) or {})
    reads = getattr(getattr(runner, "config", None), "obs_keys", None) or [k for k in shapes if k != "action"]
    for key in reads:
        shape = shapes.get(key)
        if key not in env_shapes:
            raise PolicyError(
                f"{where}: the policy reads observation {key!r}, which the {policy_obs}-mode env of "
                f"{suite} does not give (it gives {', '.join(env_shapes)})"
            )
        if shape is not None and env_shapes[key] is not None and tuple(shape) != env_shapes[key]:
            raise PolicyError(
                f"{where}: the policy reads {key!r} of shape {tuple(shape)}; the {suite} env gives {env_shapes[key]}"
            )
    # Cameras render at the size of the pool's images (so rollouts can join that pool); the policy
    # resizes them to its own input size.
    camera = (getattr(runner, "obs_shapes", None) or {}).get("agentview_rgb")
    image_size = int(camera[0]) if camera else int(getattr(getattr(runner, "config", None), "image_size", 128))
    return ResolvedPolicy(ActorSpec(str(path.resolve()), ema, mtime_ns), policy_obs, image_size, requested)
