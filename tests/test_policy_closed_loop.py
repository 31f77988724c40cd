"""Closed-loop checks in the real sim, with scripted stand-ins for the policy."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from steerlab.policy.closed_loop import AXES, motion_agreement, point_reaching, rollout, task_success  # noqa: E402


class Scripted:
    """Acts like a `Policy`: "move <dir>" moves 3 cm per step that way, anything else stands still."""

    uses_state = False

    def __init__(self):
        self.seen = []

    def reset(self):
        pass

    def act(self, image, command, state=None):
        assert image.dtype == np.uint8 and image.shape[-1] == 3
        self.seen.append(command)
        action = np.zeros(7, np.float32)
        action[6] = 1.0
        word = command.removeprefix("move ")
        if word in AXES:
            action[:3] = 0.03 * np.asarray(AXES[word])
        return action


def test_motion_agreement_scores_a_following_and_a_still_policy():
    result = motion_agreement(Scripted(), seeds=[0], directions=("left", "up", "backward"), steps=3)
    assert result["agreement"] == 1.0
    assert all(r["along_m"] > 0.05 for r in result["rows"])
    assert result["paths"][(0, "left")].shape == (4, 3)

    class Contrary(Scripted):
        def act(self, image, command, state=None):
            return super().act(image, {"move left": "move right"}.get(command, command), state)

    assert motion_agreement(Contrary(), seeds=[0], directions=("left",), steps=3)["agreement"] == 0.0


def test_point_reaching_and_task_success_fail_for_a_still_policy():
    policy = Scripted()
    result = point_reaching(policy, seeds=[0], steps=2)
    assert result["reached"] == 0.0 and result["rows"][0]["miss_m"] > 0.02
    assert policy.seen[0].startswith("reach for the object at [")
    success = task_success(policy, "reach", episodes=2, seed=0)
    assert success["success"] == 0.0 and success["success_se"] == 0.0 and len(success["results"]) == 2
    assert policy.seen[-1] == success["results"][-1]["instruction"]


def test_rollout_records_paths_and_images():
    from steerlab import sim

    task, layout = sim.sample_task("reach", np.random.default_rng(3))
    env = sim.SteerEnv(task, image_size=64)
    try:
        run = rollout(Scripted(), env, "move forward", steps=2, seed=3, layout=layout, record_images=True)
    finally:
        env.close()
    assert run.tool_path.shape == (3, 3) and run.gripper_pixels.shape == (3, 2) and run.actions.shape == (2, 7)
    assert len(run.images) == 3 and run.tool_path[-1, 0] > run.tool_path[0, 0]
