"""The simulated world: WidowX arm, tabletop scene, policy camera, env and task predicates.

Importing it registers `SteerEnv` with gymnasium as `ENV_ID`: ``gymnasium.make(ENV_ID, family=...,
split=..., task_seed=..., image_size=...)`` (or ``gymnasium.make("steerlab.sim:" + ENV_ID)``
without importing first).
"""

import gymnasium

from steerlab.sim.camera import Camera, to_pixels
from steerlab.sim.catalog import (
    ALL_SPECS,
    COLOURS,
    HELD_OUT_NAMES,
    HELD_OUT_OBJECTS,
    TARGET_NAMES,
    TARGETS,
    TRAIN_OBJECT_NAMES,
    TRAIN_OBJECTS,
    ObjectSpec,
    colour_of,
    get_spec,
    recolour,
    variant_base,
)
from steerlab.sim.env import SteerEnv, check_action
from steerlab.sim.kinematics import ArmKinematics, euler_to_mat, mat_to_euler, tool_mat, tool_rpy
from steerlab.sim.scene import Instance, Layout, build_model
from steerlab.sim.tasks import (
    CHALLENGES,
    FAMILIES,
    FOOD,
    HORIZON,
    SPLIT_FAMILIES,
    SPLITS,
    TOYS,
    TaskSpec,
    WorldState,
    evaluate,
    make_task,
    sample_layout,
    sample_task,
    scene_instances,
    target_instance,
)

ENV_ID = "steerlab/WidowXTabletop-v0"
if ENV_ID not in gymnasium.registry:  # importing twice (a reload) registers once
    gymnasium.register(ENV_ID, entry_point="steerlab.sim.env:SteerEnv")

__all__ = [
    "ENV_ID",
    "Camera",
    "to_pixels",
    "ALL_SPECS",
    "COLOURS",
    "HELD_OUT_NAMES",
    "HELD_OUT_OBJECTS",
    "TARGET_NAMES",
    "TARGETS",
    "TRAIN_OBJECT_NAMES",
    "TRAIN_OBJECTS",
    "ObjectSpec",
    "colour_of",
    "get_spec",
    "recolour",
    "variant_base",
    "SteerEnv",
    "check_action",
    "ArmKinematics",
    "euler_to_mat",
    "mat_to_euler",
    "tool_mat",
    "tool_rpy",
    "Instance",
    "Layout",
    "build_model",
    "CHALLENGES",
    "FAMILIES",
    "FOOD",
    "HORIZON",
    "SPLIT_FAMILIES",
    "SPLITS",
    "TOYS",
    "TaskSpec",
    "WorldState",
    "evaluate",
    "make_task",
    "sample_layout",
    "sample_task",
    "scene_instances",
    "target_instance",
]
