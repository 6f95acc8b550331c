"""The fast simulation (envs/fast_sim.py, `sim='fast'`) against robosuite's own step
(`sim='exact'`): the same states to the constraint solver's tolerance after a fixed-action episode
on one task of each suite, and LIBERO's success check giving the same verdicts on scripted-expert
episodes recorded under `exact` and replayed under `fast`. The whole-suite fidelity table (expert
success fast vs exact, closed loop) is docs/fidelity.md (`bench/fidelity.py`)."""

from __future__ import annotations

import numpy as np
import pytest

from envs.libero_env import make
from envs.suites import SIM_MODES

# One task of each suite, official initial state 0, for the fixed-action episode.
FIXED_TASKS = [("libero_spatial", 0), ("libero_object", 0), ("libero_goal", 7), ("libero_10", 0)]
FIXED_STEPS = 50
# The two paths differ only in the constraint solver's warm start: the arm and fingers (no contact
# with anything in these episodes) stay alike to rounding, and what differs is the contact solution
# of objects resting on the table or settling into place. Measured (this action sequence, seed 0;
# largest |fast - exact| over the 51 states of the episode, on a 2-core machine at commit 599c908):
#                      libero_spatial 0  libero_object 0  libero_goal 7  libero_10 0
#   qpos, all          9.2e-08           3.5e-08          1.0e-06        2.2e-06
#   qvel, all          3.5e-05           1.0e-08          5.1e-05        4.2e-06
#   qpos, arm+fingers  6.2e-15           1.8e-13          8.9e-16        4.2e-12
# (libero_object's and libero_10's figures are already there after the reset's 5 settle steps:
# objects settling on the table, in libero_10 0 the alphabet soup can's orientation; the qvel peaks
# are single steps of an object's contact, decaying about 4x a step after them.) Seeds 1 and 2
# gave at most 1.2e-06 (qpos) and 7.8e-05 (qvel). Tolerances: 45x, 13x and 2000x above the largest
# measured.
QPOS_TOL = 1e-4  # radians / metres
QVEL_TOL = 1e-3  # rad/s / m/s
ARM_QPOS_TOL = 1e-8  # the robot's arm and finger joints

# Scripted-expert episodes recorded under exact and replayed under fast: libero_goal 7 is "turn on
# the stove", an articulated fixture: its TurnOn predicate reads the knob's joint (turned through
# contact), and LIBERO's _post_process, which the fast step calls itself, switches the burner's
# marker site on from it (compared at the episode's end, with every site's visibility).
# (libero_object 0, whose expert takes 30 steps more, gave the same; left out for the file's time.)
EXPERT_TASKS = [("libero_spatial", 0), ("libero_goal", 7)]
# Largest |first success step fast - exact| allowed. Measured: 0 steps on all 15 episodes tried
# (the tasks above, libero_object 0, libero_goal 0 "open the middle drawer" and libero_10 2 "turn
# on the stove and put the moka pot on it", official initial states 0-2 each; first successes at
# steps 86-220; at commit 7599643, whose fast kernel 599c908 repacked), and the per-step verdicts
# agreed at every step of all of them.
FIRST_SUCCESS_TOL = 2


_ENVS: dict[tuple[str, int, str], object] = {}


@pytest.fixture(scope="module")
def envs():
    """One env per (suite, task, sim), built when first asked for and shared by the tests here;
    state mode without image textures (nothing here renders; the physics is bit-identical and a
    build takes half the time: 3.2 s against 6.3 s on the quiet machine)."""

    def get(suite: str, task: int, sim: str):
        key = (suite, task, sim)
        if key not in _ENVS:
            _ENVS[key] = make(suite, task, sim=sim, textures=False)
        return _ENVS[key]

    yield get
    for env in _ENVS.values():
        env.close()
    _ENVS.clear()


def fixed_actions(n: int = FIXED_STEPS, seed: int = 0) -> np.ndarray:
    """Uniform random arm deltas, gripper commands of exactly +-1 (a gripper that opens and closes)."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (n, 7))
    actions[:, 6] = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    return actions


def states_of(env, actions: np.ndarray) -> np.ndarray:
    """The flattened states [time, qpos, qvel] after the reset to official state 0 and after each step."""
    env.reset(0)
    states = [env.get_state()]
    for a in actions:
        env.step(a)
        states.append(env.get_state())
    return np.array(states)


def test_unknown_sim_mode_is_refused_naming_the_valid_ones():
    with pytest.raises(ValueError, match="unknown sim mode 'bogus'") as e:
        make("libero_object", 0, sim="bogus")
    for mode in SIM_MODES:
        assert mode in str(e.value)
    assert set(SIM_MODES) == {"fast", "exact"}


def test_opspace_matrices_match_robosuites_pseudo_inverse_version():
    from robosuite.utils.control_utils import opspace_matrices as robosuite_opspace

    from envs.fast_sim import opspace_matrices

    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.normal(size=(7, 7))
        mass = a @ a.T + 0.05 * np.eye(7)  # a Panda's arm inertia is positive definite
        j = rng.normal(size=(6, 7))
        j_pos, j_ori = j[:3].copy(), j[3:].copy()
        for ours, theirs in zip(opspace_matrices(mass, j, j_pos, j_ori), robosuite_opspace(mass, j, j_pos, j_ori)):
            np.testing.assert_allclose(ours, theirs, rtol=1e-8, atol=1e-10 * np.abs(theirs).max())
    # a singular Jacobian (a row of zeros): the pseudo-inverse, as robosuite's, and nothing raised
    j[2] = 0.0
    j_pos, j_ori = j[:3].copy(), j[3:].copy()
    for ours, theirs in zip(opspace_matrices(mass, j, j_pos, j_ori), robosuite_opspace(mass, j, j_pos, j_ori)):
        np.testing.assert_allclose(ours, theirs, rtol=1e-8, atol=1e-10 * np.abs(theirs).max())


@pytest.mark.slow
@pytest.mark.parametrize("suite,task", FIXED_TASKS, ids=[f"{s}-{t}" for s, t in FIXED_TASKS])
def test_fixed_action_episode_stays_within_tolerance_of_exact(envs, suite, task):
    actions = fixed_actions()
    exact, fast = envs(suite, task, "exact"), envs(suite, task, "fast")
    want, got = states_of(exact, actions), states_of(fast, actions)
    assert want.shape == got.shape == (FIXED_STEPS + 1, 1 + exact._model.nq + exact._model.nv)
    nq = exact._model.nq
    np.testing.assert_array_equal(got[:, 0], want[:, 0])  # sim time: the same substeps
    dq = np.abs(got[:, 1 : 1 + nq] - want[:, 1 : 1 + nq]).max()
    dv = np.abs(got[:, 1 + nq :] - want[:, 1 + nq :]).max()
    robot = exact._robot
    arm = 1 + np.array([*robot._ref_joint_pos_indexes, *robot._ref_gripper_joint_pos_indexes])
    da = np.abs(got[:, arm] - want[:, arm]).max()
    assert dq <= QPOS_TOL, f"{suite}/{task}: largest qpos difference {dq:.2e} > {QPOS_TOL:.0e}"
    assert dv <= QVEL_TOL, f"{suite}/{task}: largest qvel difference {dv:.2e} > {QVEL_TOL:.0e}"
    assert da <= ARM_QPOS_TOL, f"{suite}/{task}: largest arm/finger qpos difference {da:.2e} > {ARM_QPOS_TOL:.0e}"
    # Not trivially equal: the episode moved the arm and the gripper.
    assert np.abs(want[-1, 1 : 1 + nq] - want[0, 1 : 1 + nq]).max() > 0.05


def record_expert(env, init_state: int = 0, after_success: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """A scripted-expert episode as run_expert_episode runs it (to the program's end and its settle
    steps, or the horizon), except that it goes on past the first success, for `after_success`
    steps at most: its actions and LIBERO's success check after every step."""
    from envs.experts import SETTLE_AFTER_DONE, expert_for

    env.reset(init_state)
    expert = expert_for(env)
    expert.reset(env)
    actions, success = [], []
    settle = 0
    for _ in range(env.spec.horizon):
        a = expert.act(env)
        if expert.done:
            settle += 1
            if settle > SETTLE_AFTER_DONE:
                break
        env.step(a)
        actions.append(a)
        success.append(env.success())
        if any(success) and len(success) - success.index(True) > after_success:
            break
    return np.array(actions), np.array(success)


def replay(env, actions: np.ndarray, init_state: int = 0) -> np.ndarray:
    env.reset(init_state)
    success = []
    for a in actions:
        env.step(a)
        success.append(env.success())
    return np.array(success)


@pytest.mark.slow
@pytest.mark.parametrize("suite,task", EXPERT_TASKS, ids=[f"{s}-{t}" for s, t in EXPERT_TASKS])
def test_success_check_gives_the_same_verdict_on_recorded_expert_episodes(envs, suite, task):
    exact, fast = envs(suite, task, "exact"), envs(suite, task, "fast")
    actions, want = record_expert(exact)
    assert want.any(), f"{suite}/{task}: the expert did not succeed under exact; nothing to compare"
    got = replay(fast, actions)
    # LIBERO's _post_process state (a burner shown on): which sites each env's model shows (LIBERO
    # toggles a site's alpha a -> 1 - a, so the alpha itself keeps the env's history; its sign not)
    shown = {sim: env.raw.sim.model.site_rgba[:, 3] > 0 for sim, env in (("exact", exact), ("fast", fast))}
    np.testing.assert_array_equal(shown["fast"], shown["exact"])
    if suite == "libero_goal" and task == 7:
        assert shown["fast"][fast.raw.sim.model.site_name2id("flat_stove_1_burner")]
    assert got.any() == want.any()  # LIBERO's verdict: ever succeeded
    assert got[-1] == want[-1]  # and in the state the episode ends in
    first_want, first_got = int(np.argmax(want)), int(np.argmax(got))
    assert abs(first_got - first_want) <= FIRST_SUCCESS_TOL, (
        f"{suite}/{task}: first success at step {first_got} under fast, {first_want} under exact"
    )


@pytest.mark.slow
def test_fast_env_reports_the_same_observations_as_exact(envs):
    exact, fast = envs("libero_goal", 7, "exact"), envs("libero_goal", 7, "fast")
    assert exact.sim == "exact" and fast.sim == "fast"
    assert "sim=fast" in repr(fast) and "sim=exact" in repr(exact)
    assert repr(fast).replace("sim=fast", "sim=exact") == repr(exact)
    a = fixed_actions(1)[0]
    for want, got in [(exact.reset(0), fast.reset(0)), (exact.step(a)[0], fast.step(a)[0])]:
        assert list(got) == list(want)
        for k in want:
            assert got[k].shape == want[k].shape and got[k].dtype == want[k].dtype, k
            np.testing.assert_allclose(got[k], want[k], atol=1e-4, err_msg=k)
    # the default is fast
    assert make.__kwdefaults__["sim"] == "fast"
