"""Steerability checks in the real sim, with scripted stand-ins for the policy."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from steerlab.control.steerability import AXES, motion_agreement, point_reaching  # noqa: E402


class Scripted:
    """Acts like a `Policy`: "move <dir>" moves 3 cm per step that way, anything else stands still."""

    def __init__(self, swap=None):
        self.seen, self.swap = [], swap or {}

    def act(self, image, command, state=None):
        assert image.dtype == np.uint8 and image.shape[-1] == 3
        self.seen.append(command)
        action = np.zeros(7, np.float32)
        action[6] = 1.0
        word = self.swap.get(command, command).removeprefix("move ")
        if word in AXES:
            action[:3] = 0.03 * np.asarray(AXES[word])
        return action


def test_motion_agreement_scores_following_and_contrary_policies():
    result = motion_agreement(Scripted(), seeds=[0], directions=("left", "up", "backward"), steps=3)
    assert result["agreement"] == 1.0
    assert all(r["along_m"] > 0.05 for r in result["rows"])
    path = result["paths"][(0, "left")]
    assert path.shape == (4, 3) and path[-1, 1] > path[0, 1]
    contrary = motion_agreement(
        Scripted({"move left": "move right"}), seeds=[0], directions=("left",), steps=3
    )
    assert contrary["agreement"] == 0.0 and contrary["rows"][0]["cosine"] < -0.9


def test_point_reaching_fails_for_a_still_policy():
    policy = Scripted()
    result = point_reaching(policy, seeds=[0], steps=2)
    assert result["reached"] == 0.0 and result["rows"][0]["miss_m"] > 0.02
    assert policy.seen[0].startswith("reach for the object at [")
    assert result["paths"][0].shape == (3, 3)
