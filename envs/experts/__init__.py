"""Scripted experts for LIBERO tasks, from simulator object poses and OSC_POSE delta actions.

An expert is a small program over reusable primitives (move, descend with a stall detector, grasp
with a stall detector, lift, carry, release, retreat, drawer pull/push, knob turn), composed per task
from the task's BDDL goal predicates; a few tasks add a per-task override in `TASK_OVERRIDES`.
Every target is read from the simulator while the episode runs (object poses, collision-geometry
bounding boxes, region sites), so the experts also work from E_aug-perturbed initial states; they
use no randomness, so an episode is a deterministic function of its initial state.

Modules, each importing only those above it:
  - `scene`: the shared constants (action scales, gripper dimensions, clearance), rotations
    (`rotz`, `rot_error`, `wrap_half_turn`, `yaw_of`), `Scene` (what an expert may read from the
    simulator) and its geometry helpers; the action format;
  - `motion`: `servo` (one action towards a pose), `Hand`, and the motion primitives (`move_to`,
    `guarded`, `descend`, `actuate_gripper`, `follow`); how primitives are written (generators);
  - `grasping`: `Grasp`, the gripper's footprint constants, `closing_axis`, `extent`,
    `grasp_clearance`, `grasp_candidates`, `handle_grasps`, `grasp_for`, `graspable`;
  - `clearance`: `obstacle_top`, `Footprint`, `required_z`, `clear_path` (carrying clear of things);
  - `skills`: `pick`, `slide_clear`, `place`, `push`, `turn_knob`, `operate_drawer`;
  - `programs`: goal predicates -> programs (`site_owner`, `free_spot`, `place_target`,
    `pick_and_place`, `articulated_region`, `plan_from_goal`, `program_from_goal`);
  - `expert`: `TASK_OVERRIDES`, `Expert`, `expert_for`, `run_expert_episode`.

Every public name of those modules is re-exported here (`from envs.experts import
run_expert_episode`, `experts.closing_axis`). They are the same objects as in the modules, but the
modules look each other's names up in their own namespaces: to replace a function for a test,
patch it in the module that calls it (e.g. `envs.experts.expert.program_from_goal`), not here.
"""

from __future__ import annotations

from envs.experts.clearance import Footprint, clear_path, obstacle_top, required_z
from envs.experts.expert import (
    MAX_ACTION_STEP,
    SETTLE_AFTER_DONE,
    TASK_OVERRIDES,
    Expert,
    expert_for,
    run_expert_episode,
)
from envs.experts.grasping import (
    COMFORT_REACH,
    FINGER_HEIGHT,
    FINGER_THICKNESS,
    FINGERS_HALF,
    HAND_ABOVE_EEF,
    HAND_HALF,
    REACH_PENALTY,
    RIM_PRESHAPE,
    Grasp,
    closing_axis,
    extent,
    grasp_candidates,
    grasp_clearance,
    grasp_for,
    graspable,
    handle_grasps,
)
from envs.experts.motion import ABORTED, Hand, actuate_gripper, descend, follow, guarded, move_to, servo
from envs.experts.programs import (
    articulated_region,
    free_spot,
    pick_and_place,
    place_target,
    plan_from_goal,
    program_from_goal,
    site_owner,
)
from envs.experts.scene import (
    CLEARANCE,
    FINGER_BELOW_EEF,
    GRIP_CLOSE,
    GRIP_OPEN,
    GRIPPER_COMMAND_STEP,
    GRIPPER_FULL_OPENING,
    GRIPPER_MAX_WIDTH,
    POS_SCALE,
    R_DOWN,
    ROT_SCALE,
    Action,
    Program,
    Scene,
    rot_error,
    rotz,
    wrap_half_turn,
    yaw_of,
)
from envs.experts.skills import operate_drawer, pick, place, push, slide_clear, turn_knob

__all__ = [
    # scene
    "CLEARANCE",
    "FINGER_BELOW_EEF",
    "GRIP_CLOSE",
    "GRIP_OPEN",
    "GRIPPER_COMMAND_STEP",
    "GRIPPER_FULL_OPENING",
    "GRIPPER_MAX_WIDTH",
    "POS_SCALE",
    "R_DOWN",
    "ROT_SCALE",
    "Action",
    "Program",
    "Scene",
    "rot_error",
    "rotz",
    "wrap_half_turn",
    "yaw_of",
    # motion
    "ABORTED",
    "Hand",
    "actuate_gripper",
    "descend",
    "follow",
    "guarded",
    "move_to",
    "servo",
    # grasping
    "COMFORT_REACH",
    "FINGER_HEIGHT",
    "FINGER_THICKNESS",
    "FINGERS_HALF",
    "HAND_ABOVE_EEF",
    "HAND_HALF",
    "REACH_PENALTY",
    "RIM_PRESHAPE",
    "Grasp",
    "closing_axis",
    "extent",
    "grasp_candidates",
    "grasp_clearance",
    "grasp_for",
    "graspable",
    "handle_grasps",
    # clearance
    "Footprint",
    "clear_path",
    "obstacle_top",
    "required_z",
    # skills
    "operate_drawer",
    "pick",
    "place",
    "push",
    "slide_clear",
    "turn_knob",
    # programs
    "articulated_region",
    "free_spot",
    "pick_and_place",
    "place_target",
    "plan_from_goal",
    "program_from_goal",
    "site_owner",
    # expert
    "MAX_ACTION_STEP",
    "SETTLE_AFTER_DONE",
    "TASK_OVERRIDES",
    "Expert",
    "expert_for",
    "run_expert_episode",
]
