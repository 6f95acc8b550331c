"""LIBERO's control step with one MuJoCo pass per physics substep: the `fast` simulation.

robosuite 1.4's `MujocoEnv.step` runs 25 physics substeps per 20 Hz control step. Each substep
calls `sim.forward()` (a whole forward pass: kinematics, collisions, constraint solve), then the
OSC controller's `update()` calls it again, then `mj_step` runs a third forward before it
integrates; robosuite then walks every observable (all disabled here) and, after the last substep,
computes a reward and builds an observation dict that LiberoEnv throws away.

MuJoCo's own split of `mj_step` serves a controller in the loop with one pass: `mj_step1` computes
everything that depends on positions and velocities (kinematics, Jacobians, the mass matrix, bias
forces, contacts), the controller reads it and writes `ctrl`, and `mj_step2` computes the
accelerations and integrates (Euler, LIBERO's integrator). `FastStepper.step` is robosuite's
control step in that form, with the same controller (OSC_POSE: the goal from robosuite's own
`set_goal`, torques by its `opspace_matrices` (its pseudo-inverses of positive definite matrices
taken as inverses, see `opspace_matrices` here) and its own `nullspace_torques`, in the same order
of operations), the same torque clipping, the same gripper command ramp and the same LIBERO
post-processing (`_post_process`: object states such as a stove switched on). The extra forward
passes of the exact path only recompute what the state already determines; what they do change is
the constraint solver's warm start (`qacc_warmstart`), so the two paths agree to solver tolerance,
not bit for bit (`bench/fidelity.py`, docs/fidelity.md, tests/test_fast_sim.py).

Invariant: when a control step starts, the position/velocity stage of the current state is
computed (after `mj_forward` at a reset or `set_state`, and after the `mj_step1` that ends every
fast step, which the observation and LIBERO's success check read).
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

from envs.libero_env import import_robosuite

import_robosuite()  # robosuite without its macro-file notice, before its modules below
from robosuite.utils.control_utils import nullspace_torques as _nullspace_torques  # noqa: E402


class FastStepper:
    """robosuite's control step for LIBERO's Panda arm under OSC_POSE, one MuJoCo pass a substep."""

    def __init__(self, raw):
        robot = raw.robots[0]
        controller = robot.controller
        if type(controller).__name__ != "OperationalSpaceController" or controller.impedance_mode != "fixed":
            raise NotImplementedError(f"fast simulation supports OSC_POSE with fixed impedance, got {controller}")
        if controller.interpolator_pos is not None or controller.interpolator_ori is not None:
            raise NotImplementedError("fast simulation supports OSC without interpolators (LIBERO's setting)")
        self.raw, self.robot = raw, robot
        self.m, self.d = raw.sim.model._model, raw.sim.data._data
        if self.m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
            raise NotImplementedError("mj_step1/mj_step2 need the Euler integrator (LIBERO's)")
        self.substeps = int(raw.control_timestep / raw.model_timestep)
        self.site = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, controller.eef_name)
        self.qpos_index = np.asarray(controller.qpos_index)
        self.qvel_index = np.asarray(controller.qvel_index)
        self.arm_actuators = np.asarray(robot._ref_joint_actuator_indexes)
        self.torque_low, self.torque_high = robot.torque_limits
        gripper = robot.gripper
        self.gripper = gripper
        self.gripper_actuators = np.array([raw.sim.model.actuator_name2id(a) for a in gripper.actuators])
        ctrl_range = self.m.actuator_ctrlrange[self.gripper_actuators]
        self.gripper_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self.gripper_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        self.control_dim = controller.control_dim
        nv = self.m.nv
        self._jacp = np.zeros((3, nv))
        self._jacr = np.zeros((3, nv))
        self._mass = np.zeros((nv, nv))
        if len(self.qvel_index) != 7 or len(self.gripper_actuators) != 2:
            raise NotImplementedError("fast simulation supports a 7-joint arm with a 2-finger gripper (LIBERO's Panda)")
        d = self.d
        # Views of MjData's arrays (the same memory every call; MjData lives as long as the env).
        self._views = (d.qpos, d.qvel, d.qM, d.qfrc_bias, d.site_xpos, d.site_xmat, d.ctrl)
        self.static_params = np.concatenate(
            [self.torque_low, self.torque_high, self.gripper_bias, self.gripper_weight, [self.gripper.speed]]
        ).astype(np.float64)
        self.index = np.concatenate(
            [self.qpos_index, self.qvel_index, self.arm_actuators, self.gripper_actuators, [self.site]]
        ).astype(np.int64)

    def step(self, action: np.ndarray) -> None:
        """One control step of `action` (arm deltas, gripper), as robosuite's `step` computes it
        for the sim, without its observation, reward and observables."""
        # robosuite builds a new controller at every reset: take the current one
        raw, m, d, c = self.raw, self.m, self.d, self.robot.controller
        raw.timestep += 1
        # robosuite's set_goal, from the pose update() would read (the state's positions are current)
        c.ee_pos = np.array(d.site_xpos[self.site])
        c.ee_ori_mat = np.array(d.site_xmat[self.site].reshape([3, 3]))
        c.new_update = False
        c.set_goal(action[: self.control_dim])
        # What the kernel reads for this control step, packed (numba checks every argument's type
        # at every call): the goal, the nullspace posture, the gripper command and its direction.
        # robosuite's format_action broadcasts a reset's 1-element command to the 2 fingers.
        goal = np.concatenate(
            [
                np.ravel(c.goal_pos),
                np.ravel(c.goal_ori),
                np.ravel(c.initial_joint),
                np.broadcast_to(self.gripper.current_action, (2,)),
                [np.sign(action[self.control_dim])],
            ]
        ).astype(np.float64)
        params = np.concatenate([c.kp, c.kd, self.static_params, [float(c.uncoupling)]]).astype(np.float64)
        step1, step2, jac, full_m, kernel = (
            mujoco.mj_step1,
            mujoco.mj_step2,
            mujoco.mj_jacSite,
            mujoco.mj_fullM,
            _substep,
        )
        jacp, jacr, mass, site, index = self._jacp, self._jacr, self._mass, self.site, self.index
        qpos, qvel, qm, bias, xpos, xmat, ctrl = self._views
        for i in range(self.substeps):
            if i:
                step1(m, d)
            jac(m, d, jacp, jacr, site)
            full_m(m, mass, qm)
            kernel(jacp, jacr, mass, qpos, qvel, bias, xpos, xmat, ctrl, goal, params, index)
            step2(m, d)
        self.gripper.current_action = goal[_GRIPPER].copy()
        step1(m, d)  # the new state's positions and velocities: observations, success, next step
        raw.cur_time += raw.control_timestep
        raw._post_process()  # LIBERO's object-state updates (robosuite's _post_action)
        c.new_update = True


# Layout of the kernel's `goal` vector (per control step) and `params` / `index` (per env).
_GOAL_POS, _GOAL_ORI, _INITIAL_JOINT, _GRIPPER, _GRIP_SIGN = slice(0, 3), slice(3, 12), slice(12, 19), slice(19, 21), 21


@numba.njit(cache=True)
def _orientation_error(desired, current):
    # robosuite.utils.control_utils.orientation_error
    rc1, rc2, rc3 = current[0:3, 0], current[0:3, 1], current[0:3, 2]
    rd1, rd2, rd3 = desired[0:3, 0], desired[0:3, 1], desired[0:3, 2]
    return 0.5 * (np.cross(rc1, rd1) + np.cross(rc2, rd2) + np.cross(rc3, rd3))


@numba.njit(cache=True)
def _inverse3(a):
    # the inverse of a 3x3 matrix by its adjugate
    inv = np.empty((3, 3))
    inv[0, 0] = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    inv[0, 1] = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    inv[0, 2] = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    inv[1, 0] = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    inv[1, 1] = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    inv[1, 2] = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    inv[2, 0] = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    inv[2, 1] = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    inv[2, 2] = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    det = a[0, 0] * inv[0, 0] + a[0, 1] * inv[1, 0] + a[0, 2] * inv[2, 0]
    return inv / det


@numba.njit(cache=True)
def _pd_inverse(a):
    # the inverse where it exists (robosuite's pseudo-inverse is then the same matrix), else the
    # pseudo-inverse itself: a singular or non-finite matrix (a sim gone unstable) gives what
    # robosuite's controller gives and raises nothing (the env reports the instability)
    # (every branch C-contiguous: numba types the result as one layout, and '@' on others is slower)
    try:
        inv = _inverse3(a) if a.shape[0] == 3 else np.ascontiguousarray(np.linalg.inv(a))
    except Exception:
        return np.ascontiguousarray(np.linalg.pinv(a))
    if not np.isfinite(inv).all():
        return np.ascontiguousarray(np.linalg.pinv(a))
    return inv


@numba.njit(cache=True)
def opspace_matrices(mass_matrix, j_full, j_pos, j_ori):
    """robosuite's `opspace_matrices` (the OSC's task-space inertias and nullspace projector) with
    its three SVD pseudo-inverses of the operational-space matrices J M^-1 J^T taken as inverses
    (LU for the 6x6, the adjugate for the 3x3 blocks) wherever they exist. Those matrices are
    symmetric positive definite wherever the arm's Jacobian has full rank, and there a
    pseudo-inverse is the inverse; numpy's cut-off (singular values below 1e-15 of the largest)
    only acts on an exactly singular one, for which the pseudo-inverse is still taken. Agreement
    with robosuite's: tests/test_fast_sim.py. The SVDs were most of the kernel's time (about a
    sixth of a fast step)."""
    mass_inv = np.ascontiguousarray(np.linalg.inv(mass_matrix))
    j_full_t = np.ascontiguousarray(j_full.T)
    lambda_full = _pd_inverse(j_full @ mass_inv @ j_full_t)
    lambda_pos = _pd_inverse(j_pos @ mass_inv @ np.ascontiguousarray(j_pos.T))
    lambda_ori = _pd_inverse(j_ori @ mass_inv @ np.ascontiguousarray(j_ori.T))
    jbar = (mass_inv @ j_full_t) @ lambda_full
    nullspace_matrix = np.eye(j_full.shape[1]) - jbar @ j_full
    return lambda_full, lambda_pos, lambda_ori, nullspace_matrix


@numba.njit(cache=True)
def _substep(jacp, jacr, mass_full, qpos, qvel, qfrc_bias, site_xpos, site_xmat, ctrl, goal, params, index):
    """One substep of robosuite's OSC_POSE controller and Panda gripper, writing `ctrl`: what
    `Controller.update`, `OperationalSpaceController.run_controller`, the torque clip of
    `SingleArm.control` and `Manipulator.grip_action` compute, in their order of operations.
    `goal`: goal position, goal orientation (3x3), nullspace posture, gripper command (updated
    here), gripper direction; `params`: kp, kd, torque limits, gripper ctrl bias and weight, gripper
    speed, uncoupling; `index`: arm qpos, arm dofs, arm actuators, gripper actuators, the hand site."""
    n = 7
    qpos_index, qvel_index, arm_actuators, gripper_actuators = index[0:7], index[7:14], index[14:21], index[21:23]
    site = index[23]
    kp, kd = params[0:6], params[6:12]
    torque_low, torque_high = params[12:19], params[19:26]
    gripper_bias, gripper_weight, gripper_speed, uncoupling = params[26:28], params[28:30], params[30], params[31]
    ee_pos = site_xpos[site]
    ee_ori_mat = site_xmat[site].reshape((3, 3))
    ee_pos_vel = jacp @ qvel
    ee_ori_vel = jacr @ qvel
    joint_pos = np.empty(n)
    joint_vel = np.empty(n)
    j_pos = np.empty((3, n))
    j_ori = np.empty((3, n))
    mass = np.empty((n, n))
    for k in range(n):
        joint_pos[k] = qpos[qpos_index[k]]
        joint_vel[k] = qvel[qvel_index[k]]
        for r in range(3):
            j_pos[r, k] = jacp[r, qvel_index[k]]
            j_ori[r, k] = jacr[r, qvel_index[k]]
        for k2 in range(n):
            mass[k, k2] = mass_full[qvel_index[k], qvel_index[k2]]
    j_full = np.vstack((j_pos, j_ori))
    ori_error = _orientation_error(goal[3:12].reshape((3, 3)), ee_ori_mat)
    desired_force = (goal[0:3] - ee_pos) * kp[0:3] + (-ee_pos_vel) * kd[0:3]
    desired_torque = ori_error * kp[3:6] + (-ee_ori_vel) * kd[3:6]
    lambda_full, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(mass, j_full, j_pos, j_ori)
    if uncoupling > 0.5:
        wrench = np.concatenate((lambda_pos @ desired_force, lambda_ori @ desired_torque))
    else:
        wrench = lambda_full @ np.concatenate((desired_force, desired_torque))
    torques = np.ascontiguousarray(j_full.T) @ wrench
    for k in range(n):
        torques[k] += qfrc_bias[qvel_index[k]]
    torques += _nullspace_torques(mass, nullspace_matrix, goal[12:19], joint_pos, joint_vel, 10.0)
    for k in range(n):
        ctrl[arm_actuators[k]] = min(max(torques[k], torque_low[k]), torque_high[k])
    # PandaGripper.format_action: the command moves `speed` per substep toward the action's sign
    sign = goal[21]
    goal[19] = min(max(goal[19] - gripper_speed * sign, -1.0), 1.0)
    goal[20] = min(max(goal[20] + gripper_speed * sign, -1.0), 1.0)
    for k in range(2):
        ctrl[gripper_actuators[k]] = gripper_bias[k] + gripper_weight[k] * goal[19 + k]
