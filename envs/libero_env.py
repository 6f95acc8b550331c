"""One LIBERO task as a small env: reset to an official initial state (optionally E_aug-perturbed),
step 7-D OSC_POSE delta actions, LIBERO's own BDDL success check, state or camera observations.

Observation keys follow the LIBERO HDF5 datasets, so imported demos and our rollouts share them:
  joint_states (7,) arm joint angles; gripper_states (2,) finger joint positions;
  ee_states (6,) end-effector position + axis-angle orientation (LIBERO's create_dataset.py);
  state mode adds object_states: for each entity the BDDL goal predicates name (objects,
  fixtures, regions; in predicate order) its pose, pos (3) + quat xyzw (4), and a joint position
  (1: the hinge/slide joint of an entity in an open/close/turnon/turnoff predicate, else 0; a pose
  alone does not show a knob turned), zero-padded to the suite's largest task: 16 for
  libero_spatial, libero_object and libero_goal (2 entities), 32 for libero_10 (4 entities).
  rgb mode adds agentview_rgb and eye_in_hand_rgb (H, W, 3) uint8, right way up (LIBERO's HDF5
  images are stored as rendered, upside down). All float observations are float32.
Quaternions returned by this module are (x, y, z, w), robosuite's convention.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco/robosuite are imported: headless GL

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from envs.suites import SETTLE_STEPS, SIM_MODES, SUITES, TaskSpec, get_task, init_states, list_tasks, quiet_stdout

if TYPE_CHECKING:
    from envs.eaug import EAug

OBS_MODES = ("state", "rgb")
CAMERAS = {"agentview_rgb": "agentview", "eye_in_hand_rgb": "robot0_eye_in_hand"}
ENTITY_DIM = 8  # per task entity in object_states: pos (3), quat xyzw (4), joint position (1)
# Seed for LIBERO's one-off fixture placement at construction (see LiberoEnv.__init__).
FIXTURE_SEED = 0
_ARTICULATION_PREDICATES = ("open", "close", "turnon", "turnoff")
_UNSTABLE_WARNINGS = {
    mujoco.mjtWarning.mjWARN_BADQACC: "bad QACC (NaN/Inf/huge acceleration)",
    mujoco.mjtWarning.mjWARN_BADQVEL: "bad QVEL (NaN/Inf/huge velocity)",
    mujoco.mjtWarning.mjWARN_BADQPOS: "bad QPOS (NaN/Inf/huge position)",
}


_ROBOSUITE_IMPORT = threading.Lock()
GL_OFF = ("disable", "disabled", "off", "false", "0")  # MUJOCO_GL values under which nothing renders


def import_robosuite() -> None:
    """Import robosuite (under LIBERO's envs) without its package-import notice. Without a
    `robosuite/macros_private.py` (its setup_macros.py would write one into site-packages),
    robosuite's `__init__` logs "No private macro file found!" and two more warnings on its
    `robosuite_logs` logger, in every process that imports it: each simulator worker (spawned,
    it imports everything again) printed those three lines. Here the logger drops records below
    ERROR during that import only; robosuite's later warnings show as before. Every robosuite
    import of the project comes through here first (LIBERO's envs import robosuite).

    With MUJOCO_GL set to one of `GL_OFF` (a worker that never renders: `envs.workers.NO_GL`),
    robosuite's `macros.MUJOCO_GPU_RENDERING` is turned off first: robosuite would otherwise reset
    MUJOCO_GL to egl and import mujoco.egl, which starts EGL at import and maps Mesa's LLVM and
    some 40 more libraries (~59 MB resident in every evaluation worker, none of it used)."""
    with _ROBOSUITE_IMPORT:
        if "robosuite" in sys.modules:
            return
        if os.environ.get("MUJOCO_GL", "").strip().lower() in GL_OFF and "robosuite.macros" not in sys.modules:
            import importlib.util

            spec = importlib.util.find_spec("robosuite")
            path = os.path.join(spec.submodule_search_locations[0], "macros.py")
            macros_spec = importlib.util.spec_from_file_location("robosuite.macros", path)
            macros = importlib.util.module_from_spec(macros_spec)
            macros_spec.loader.exec_module(macros)  # plain constants, no robosuite import
            macros.MUJOCO_GPU_RENDERING = False
            sys.modules["robosuite.macros"] = macros
        logger = logging.getLogger("robosuite_logs")
        level = logger.level
        logger.setLevel(logging.ERROR)
        try:
            import robosuite  # noqa: F401
        finally:
            logger.setLevel(level)


def _suite_goal_entities(suite: str) -> list[list[str]]:
    import_robosuite()
    from libero.libero.envs import bddl_utils

    return [_goal_entities(bddl_utils.robosuite_parse_problem(t.bddl_file)["goal_state"]) for t in list_tasks(suite)]


def _goal_entities(goal_state) -> list[str]:
    names: list[str] = []
    for predicate in goal_state:
        for name in predicate[1:]:
            if name not in names:
                names.append(name)
    return names


def object_states_size(suite: str) -> int:
    """Length of the `object_states` vector for every task of `suite`: ENTITY_DIM times the most
    goal-predicate entities any task of the suite names (shorter tasks are zero-padded)."""
    if suite not in SUITES:
        raise ValueError(f"unknown LIBERO suite {suite!r}; valid suites: {', '.join(SUITES)}")
    return ENTITY_DIM * max(len(e) for e in _suite_goal_entities(suite))


def make(
    suite: str,
    task: int | str,
    *,
    obs: str = "state",
    image_size: int = 128,
    antialias: bool = True,
    seed: int | None = None,
    sim: str = "fast",
    textures: bool = True,
    like: LiberoEnv | None = None,
) -> LiberoEnv:
    """Build the env for one task. `seed` seeds the env's own RNG, used when reset() is given no
    seed (E_aug offsets); `antialias=False` renders without multisampling (about 1.4x faster).
    `sim`: 'fast' steps the physics with one MuJoCo pass per substep (envs/fast_sim.py), 'exact'
    with robosuite's own step (three passes per substep); they agree to the constraint solver's
    tolerance, not bit for bit. `textures=False` compiles the scene without its image textures
    (140 of a libero_object scene's 230 MB; physics unchanged, bit for bit: bench/memory.py
    --check-textures), for state-mode envs that never render; such an env refuses to render.
    `like`: an env built with the same arguments whose compiled model (and renderers, E_aug and
    placement caches) this one shares instead of compiling its own: each further env of a scene
    then costs its MjData and Python objects (~5 MB instead of ~100-230 MB), what a worker stepping
    several episodes together needs (`envs.workers`). Nothing here writes the model during an
    episode (a placement draw moves fixtures in it and puts them back before it returns), so
    envs sharing one step independently; their states are their own."""
    spec = get_task(suite, task)
    if obs not in OBS_MODES:
        raise ValueError(f"unknown obs mode {obs!r}; valid: {', '.join(OBS_MODES)}")
    if sim not in SIM_MODES:
        raise ValueError(f"unknown sim mode {sim!r}; valid: {', '.join(SIM_MODES)}")
    if not (isinstance(image_size, (int, np.integer)) and 8 <= image_size <= 1024):
        raise ValueError(f"image_size must be an int in 8..1024, got {image_size!r}")
    if not textures and obs != "state":
        raise ValueError(f"textures=False is for state-mode envs that never render, not obs={obs!r}")
    build = (spec.suite, spec.index, obs, int(image_size), bool(antialias), sim, bool(textures))
    if like is not None and like.build != build:
        raise ValueError(f"like= must be an env built with the same arguments: it is {like.build}, this one {build}")
    return LiberoEnv(
        spec,
        obs_mode=obs,
        image_size=int(image_size),
        antialias=antialias,
        seed=seed,
        sim=sim,
        textures=textures,
        like=like,
    )


def _strip_file_textures(xml: str) -> str:
    """The model XML with every image-file texture replaced by a 4x4 flat one of the same name and
    type (materials still resolve; textures play no part in physics)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    for tex in root.iter("texture"):
        if any(k.startswith("file") for k in tex.attrib):
            kept = {k: v for k, v in tex.attrib.items() if k in ("name", "type")}
            tex.attrib.clear()
            tex.attrib.update(kept, builtin="flat", width="4", height="4", rgb1="0.6 0.6 0.6", rgb2="0.6 0.6 0.6")
    return ET.tostring(root, encoding="unicode")


@contextlib.contextmanager
def _compiling(textures: bool, shared: tuple | None = None, keys: list | None = None):
    # robosuite compiles the scene inside the env's constructor (MjSim.from_xml_string), before
    # any hook of its can be set; patched for that call only (callers hold quiet_stdout's lock):
    # the compiled model comes from envs.model_cache when it holds it, and `textures=False`
    # compiles the scene with its image textures replaced by flat ones. `shared` (model key,
    # MjModel): served instead when the scene's XML has that key; the key of the model used is
    # appended to `keys`.
    from robosuite.utils.binding_utils import MjSim

    from envs.model_cache import compile_model, model_key

    original = MjSim.__dict__["from_xml_string"]

    def from_xml_string(cls, xml):
        xml = xml if textures else _strip_file_textures(xml)
        key = model_key(xml)
        if keys is not None:
            keys.append(key)
        if shared is not None and shared[0] == key:
            return cls(shared[1])
        return cls(compile_model(xml))

    MjSim.from_xml_string = classmethod(from_xml_string)
    try:
        yield
    finally:
        MjSim.from_xml_string = original


class LiberoEnv:
    action_dim = 7

    def __init__(
        self,
        spec: TaskSpec,
        *,
        obs_mode: str = "state",
        image_size: int = 128,
        antialias: bool = True,
        seed: int | None = None,
        sim: str = "fast",
        textures: bool = True,
        like: LiberoEnv | None = None,
    ):
        import_robosuite()
        from libero.libero.envs.env_wrapper import ControlEnv

        self.spec = spec
        self.obs_mode = obs_mode
        self.image_size = image_size
        self.antialias = antialias
        self.textures = textures
        self._rng = np.random.default_rng(seed)
        self._init_states = init_states(spec.suite, spec.index)
        # LIBERO samples fixture poses (cabinet, stove, rack, ...) from 2 cm regions with the
        # global numpy RNG at every non-deterministic reset, and the initial states do not record
        # them. We sample them once, under a fixed seed, and never again (resets below are
        # deterministic), so every env of a task in every process has the same fixtures and
        # reset_to(state) reproduces a scene exactly. The caller's global RNG state is kept.
        rng_state = np.random.get_state()
        np.random.seed(FIXTURE_SEED)
        try:
            keys: list[str] = []
            shared = (like._model_key, like._model) if like is not None else None
            with quiet_stdout(), _compiling(textures, shared, keys):
                wrapper = ControlEnv(
                    bddl_file_name=spec.bddl_file,
                    use_camera_obs=False,
                    has_renderer=False,
                    has_offscreen_renderer=False,
                    hard_reset=False,
                    ignore_done=True,
                    horizon=10 * spec.horizon + 1000,
                )
        finally:
            np.random.set_state(rng_state)
        self.raw = wrapper.env  # the LIBERO problem env (a robosuite MujocoEnv)
        # Observations are computed here from the sim; robosuite's observables would be computed
        # every substep and thrown away.
        for observable in self.raw._observables.values():
            observable.set_enabled(False)
        self._model = self.raw.sim.model._model
        self._data = self.raw.sim.data._data
        self._model_key = keys[-1] if keys else None
        self.build = (spec.suite, spec.index, obs_mode, int(image_size), bool(antialias), sim, bool(textures))
        self.shares_model = like is not None and self._model is like._model
        self._robot = self.raw.robots[0]
        self.sim = sim
        if sim == "fast":
            from envs.fast_sim import FastStepper

            self._fast: FastStepper | None = FastStepper(self.raw)
        else:
            self._fast = None
        problem = self.raw.parsed_problem
        self.goal_predicates = [tuple(p) for p in problem["goal_state"]]
        # Both orders come from the BDDL file as written (movable objects: its :objects, as LIBERO
        # fills objects_dict; entities: goal-predicate order), so they are the same in every
        # process: E_aug draws offsets in object_names order, object_states is laid out in
        # task_objects order. Nothing here may iterate a set of names (its order follows the
        # process's string-hash randomisation).
        self.object_names = list(self.raw.objects_dict)
        self.task_objects = _goal_entities(problem["goal_state"])
        self._articulated = {p[1] for p in self.goal_predicates if p[0] in _ARTICULATION_PREDICATES}
        self._object_states_size = object_states_size(spec.suite)
        # Renderers depend on the model only (update_scene takes the data): shared with `like`,
        # which owns (and frees) them.
        self._renderers: dict[int, mujoco.Renderer] = like._renderers if self.shares_model else {}
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[0] = 0  # robosuite hides collision geoms (group 0)
        if not antialias:
            # Read when a render context is built: 0 turns off multisample anti-aliasing.
            self._model.vis.quality.offsamples = 0
        self._t = 0
        self._ever_success = False
        self._ended: str | None = None
        self._warnings0 = np.zeros(len(_UNSTABLE_WARNINGS), dtype=np.int64)
        self.last_reset_info: dict = {}
        # E_aug's per-task and per-initial-state references and the placements drawn: functions
        # of the scene, so an env sharing `like`'s model shares them too
        self._eaug_cache: dict = like._eaug_cache if self.shares_model else {}

    # ----- episode control -------------------------------------------------------------------
    def reset(
        self,
        init_state: int | None = None,
        *,
        placement: int | None = None,
        eaug: EAug | None = None,
        seed: int | None = None,
    ) -> dict:
        """Start an episode from official initial state `init_state` (an index; None: index 0, or
        an index drawn from `seed` when one is given), or with `placement` (a seed) from a fresh
        placement LIBERO's sampler draws from the task's BDDL regions, never near an official
        state (envs/placements.py); optionally perturbed by E_aug (offsets from `seed`, or from
        the env's RNG when no seed is given; the seed used is recorded), then LIBERO's settle
        steps. Details in `last_reset_info`: `init_source` ('official' / 'sampled'),
        `init_state_index` (None for a placement), `placement_seed`, `start_digest` (the start
        state's sha1, before E_aug)."""
        n = len(self._init_states)
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        placement_info: dict = {}
        if placement is not None:
            from envs.placements import sample_placement

            if init_state is not None:
                raise ValueError(f"give init_state or placement, not both (got {init_state!r} and {placement!r})")
            key = ("placement", int(placement))
            if key not in self._eaug_cache:
                self._eaug_cache[key] = sample_placement(self, int(placement))
            start, placement_info = self._eaug_cache[key]
            index = None
        elif init_state is None:
            index = 0 if seed is None else int(np.random.default_rng(seed).integers(n))
        elif isinstance(init_state, (int, np.integer)) and 0 <= init_state < n:
            index = int(init_state)
        else:
            raise ValueError(f"init_state must be an index 0..{n - 1} (or None), got {init_state!r}")
        if index is not None:
            start = self._init_states[index]
        self._restart(start)
        offsets: dict[str, list[float]] = {}
        tries = 0
        if eaug is not None:
            from envs.eaug import perturb

            if seed is None:
                seed = int(self._rng.integers(2**31))
            offsets, tries = perturb(
                self,
                eaug,
                start,
                seed=int(seed),
                context=f"{self.spec.suite}/{self.spec.name} "
                + (f"init_state {index}" if index is not None else f"placement {placement}"),
            )
        zero = np.zeros(self.action_dim)
        for _ in range(SETTLE_STEPS):
            self.advance(zero)
        mujoco.mj_forward(self._model, self._data)  # see step()
        self._begin_episode()
        from envs.placements import state_digest

        self.last_reset_info = {
            "init_source": "official" if index is not None else "sampled",
            "init_state_index": index,
            "placement_seed": None if placement is None else int(placement),
            "start_digest": state_digest(start),
            "eaug_offsets": offsets,
            "eaug_tries": tries,
            "seed": None if seed is None else int(seed),
            **({"placement": placement_info} if placement_info else {}),
        }
        return self._obs()

    def reset_to(self, state: np.ndarray) -> dict:
        """Start an episode from a flattened sim state (no settle steps), e.g. to replay a demo.
        From a state recorded at an episode start, the same actions replay bit for bit; from a
        mid-episode state the gripper's command ramp (robosuite moves the finger command 0.01 per
        substep toward +-1; not part of the MuJoCo state) restarts at 0, as after LIBERO's reset."""
        self._restart(state)
        self._begin_episode()
        self.last_reset_info = {"init_state_index": None, "eaug_offsets": {}, "eaug_tries": 0, "seed": None}
        return self._obs()

    def _restart(self, state: np.ndarray) -> None:
        state = self._check_state(state)
        # deterministic_reset skips LIBERO's re-sampling of object and fixture placements (the
        # state below overwrites objects anyway) and robosuite's model reload.
        self.raw.deterministic_reset = True
        try:
            self.raw.reset()
        finally:
            self.raw.deterministic_reset = False
        # The gripper's command memory survives a soft reset in robosuite (a hard reset rebuilds
        # it); left alone, a gripper closed at the end of one episode closes in the next one.
        self._robot.gripper.current_action = np.zeros(self._robot.gripper.dof)
        self.set_state(state)

    def _begin_episode(self) -> None:
        self._t = 0
        self._ever_success = False
        self._ended = None
        self._warnings0 = self._warning_counts()

    def step(self, action) -> tuple[dict, bool, dict]:
        """One 20 Hz control step. done: success reached, horizon reached, or the sim went
        unstable; info: success (ever succeeded this episode), t, failure_reason ('' / 'horizon'
        / 'unstable: ...')."""
        action = self._check_action(action)
        if self._ended is not None:
            raise RuntimeError(f"episode already ended ({self._ended}); call reset() first")
        self.advance(action)
        if self._fast is None:
            # After mj_step, body and site poses are those of the last substep's start; recomputing
            # them makes observations and the success check describe the state get_state() returns
            # (robosuite's own observations lag by that one 2 ms substep). The fast step ends with
            # that computation (mj_step1).
            mujoco.mj_forward(self._model, self._data)
        self._t += 1
        reason = self._instability()
        if reason:
            self._ended = reason
            return self._obs(safe=False), True, {"success": False, "t": self._t, "failure_reason": reason}
        self._ever_success = self._ever_success or self.success()
        failure = ""
        if self._t >= self.spec.horizon:
            self._ended = "horizon"
            failure = "" if self._ever_success else "horizon"
        done = self._ever_success or self._ended is not None
        return self._obs(), done, {"success": self._ever_success, "t": self._t, "failure_reason": failure}

    def advance(self, action: np.ndarray) -> None:
        """One control step of the physics in this env's sim mode, outside the episode's
        bookkeeping (LIBERO's settle steps, E_aug's settling). In 'exact' mode robosuite's step,
        after which body poses lag one substep until the next mj_forward; in 'fast' mode they are
        current."""
        if self._fast is not None:
            self._fast.step(action)
        else:
            self.raw.step(action)

    def success(self) -> bool:
        """LIBERO's check: the AND of the task's BDDL goal predicates, in the current state."""
        return bool(self.raw._check_success())

    # ----- state ---------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Flattened MuJoCo state [time, qpos, qvel] (LIBERO's init-state and HDF5 format)."""
        return np.asarray(self.raw.sim.get_state().flatten(), dtype=np.float64)

    def set_state(self, state: np.ndarray) -> None:
        state = self._check_state(state)
        self.raw.sim.set_state_from_flattened(state)
        # The solver's warm start is not part of the state; clearing it makes the state alone
        # determine what follows (bit-identical replays from the same state).
        self._data.qacc_warmstart[:] = 0
        self.raw.sim.forward()
        self.raw._post_process()
        # robosuite's OSC controller caches the end-effector pose until its next update and keeps
        # its last goal; refreshed here, the next action is relative to the pose just set (not
        # to the pose before set_state).
        controller = self._robot.controller
        controller.update(force=True)
        controller.reset_goal()

    def _check_state(self, state) -> np.ndarray:
        state = np.asarray(state, dtype=np.float64)
        expected = 1 + self._model.nq + self._model.nv
        if state.shape != (expected,):
            raise ValueError(
                f"state must have shape ({expected},) = [time, qpos ({self._model.nq}),"
                f" qvel ({self._model.nv})] for {self.spec.name}, got {state.shape}"
            )
        if not np.isfinite(state).all():
            raise ValueError("state contains NaN or infinite values")
        return state

    def _check_action(self, action) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"action must be a numeric array of shape ({self.action_dim},), got {type(action).__name__}"
            ) from None
        if a.shape != (self.action_dim,):
            raise ValueError(
                f"action must have shape ({self.action_dim},) (OSC_POSE delta xyz, "
                f"delta axis-angle, gripper -1 open/+1 close), got shape {a.shape}"
            )
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}")
        return a

    def _warning_counts(self) -> np.ndarray:
        return np.array([self._data.warning[w].number for w in _UNSTABLE_WARNINGS], dtype=np.int64)

    def _instability(self) -> str:
        new = self._warning_counts() > self._warnings0
        if new.any():
            names = [text for (w, text), hit in zip(_UNSTABLE_WARNINGS.items(), new) if hit]
            return "unstable: MuJoCo warning " + "; ".join(names)
        if not (np.isfinite(self._data.qpos).all() and np.isfinite(self._data.qvel).all()):
            return "unstable: NaN or infinite value in qpos/qvel"
        return ""

    # ----- observations --------------------------------------------------------------------
    def observe(self) -> dict:
        """The observation of the current sim state (e.g. after set_state, to relabel a demo's
        recorded states without the cost of a reset per state)."""
        return self._obs()

    def _obs(self, safe: bool = True) -> dict:
        obs = {
            "joint_states": self.joint_states(),
            "gripper_states": self.gripper_qpos().astype(np.float32),
            "ee_states": self._ee_states(),
        }
        if self.obs_mode == "state":
            obs["object_states"] = self._object_states()
        elif safe:
            obs.update(self._render_cameras(self.image_size))
        else:  # an unstable sim may not render; keep the keys and shapes
            obs.update({k: np.zeros((self.image_size, self.image_size, 3), np.uint8) for k in CAMERAS})
        if not safe:
            for k, v in obs.items():
                if v.dtype == np.float32:
                    obs[k] = np.nan_to_num(v)
        return obs

    def joint_states(self) -> np.ndarray:
        return self._data.qpos[self._robot._ref_joint_pos_indexes].astype(np.float32)

    def _ee_states(self) -> np.ndarray:
        import robosuite.utils.transform_utils as T

        return np.concatenate([self.eef_pos(), T.quat2axisangle(self.eef_quat())]).astype(np.float32)

    def _object_states(self) -> np.ndarray:
        out = np.zeros(self._object_states_size, dtype=np.float32)
        for i, name in enumerate(self.task_objects):
            pos, quat = self.object_pose(name)
            joint = self._joint_position(name) if name in self._articulated else 0.0
            out[i * ENTITY_DIM : (i + 1) * ENTITY_DIM] = np.concatenate([pos, quat, [joint]])
        return out

    def _joint_position(self, name: str) -> float:
        obj = self.raw.get_object(name)
        for joint in getattr(obj, "joints", None) or []:
            jid = self._model.joint(joint).id
            if self._model.jnt_type[jid] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                return float(self._data.qpos[self._model.jnt_qposadr[jid]])
        return 0.0

    # ----- rendering -----------------------------------------------------------------------
    def _renderer(self, size: int) -> mujoco.Renderer:
        # Built on first use, so state-mode envs pay for a GL context only if they render.
        if size not in self._renderers:
            if not self.textures:
                raise RuntimeError(f"{self!r} was built without textures (textures=False): it does not render")
            try:
                self._renderers[size] = mujoco.Renderer(self._model, height=size, width=size)
            except Exception as e:
                gl = os.environ.get("MUJOCO_GL")
                raise RuntimeError(
                    f"cannot create a headless OpenGL context with MUJOCO_GL={gl} ({e}). EGL needs "
                    "libegl1 libegl-mesa0 libgl1-mesa-dri; the fallback is OSMesa (libosmesa6): "
                    "MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa"
                ) from e
        return self._renderers[size]

    def _render(self, camera: str, size: int) -> np.ndarray:
        renderer = self._renderer(size)
        renderer.update_scene(self._data, camera=camera, scene_option=self._scene_option)
        return renderer.render()  # mujoco.Renderer flips rows: right way up

    def _render_cameras(self, size: int) -> dict:
        return {key: self._render(cam, size) for key, cam in CAMERAS.items()}

    def first_frame(self, size: int = 128) -> np.ndarray:
        """The agentview image of the current scene, (size, size, 3) uint8, right way up."""
        return self._render(CAMERAS["agentview_rgb"], int(size))

    # ----- read-only views for scripted experts ----------------------------------------------
    def eef_pos(self) -> np.ndarray:
        return np.array(self._data.site_xpos[self._robot.eef_site_id])

    def eef_quat(self) -> np.ndarray:
        """End-effector (robot0_right_hand body) orientation, (x, y, z, w)."""
        bid = self._model.body(self._robot.robot_model.eef_name).id
        w, x, y, z = self._data.xquat[bid]
        return np.array([x, y, z, w])

    def gripper_qpos(self) -> np.ndarray:
        return np.array(self._data.qpos[self._robot._ref_gripper_joint_pos_indexes])

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose (pos, quat xyzw) of a movable object, a fixture (root body) or a region
        (its site)."""
        if name in self.raw.objects_dict or name in self.raw.fixtures_dict:
            bid = self.raw.obj_body_id[name]
            w, x, y, z = self._data.xquat[bid]
            return np.array(self._data.xpos[bid]), np.array([x, y, z, w])
        if name in self.raw.object_sites_dict:
            sid = self._model.site(name).id
            wxyz = np.empty(4)
            mujoco.mju_mat2Quat(wxyz, self._data.site_xmat[sid])
            return np.array(self._data.site_xpos[sid]), np.array([*wxyz[1:], wxyz[0]])
        valid = sorted([*self.raw.objects_dict, *self.raw.fixtures_dict, *self.raw.object_sites_dict])
        raise ValueError(f"unknown object {name!r} in {self.spec.name}; valid: {', '.join(valid)}")

    @property
    def t(self) -> int:
        return self._t

    def close(self) -> None:
        """Free the env (one whose model others share after them: it frees the renderers)."""
        if self.shares_model:
            # The model and renderers are `like`'s; robosuite's close would only free this env's
            # MjData, at the price of a full gc.collect() (0.08 s) per env: dropped instead, freed
            # with the next collection.
            self._renderers = {}
            self.raw = None
            return
        for renderer in self._renderers.values():
            # mujoco 2.3.7's Renderer has no close(); free its GL resources explicitly.
            renderer._mjr_context.free()
            renderer._gl_context.free()
        self._renderers.clear()
        if self.raw is not None:
            self.raw.close()
            self.raw = None

    def __repr__(self) -> str:
        return f"LiberoEnv({self.spec.suite}/{self.spec.index} {self.spec.name!r}, obs={self.obs_mode}, sim={self.sim})"
