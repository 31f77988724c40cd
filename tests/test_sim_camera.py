"""Policy camera: projection round trip and agreement with the renderer."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from steerlab.sim.camera import to_pixels
from steerlab.sim.env import SteerEnv
from steerlab.sim.tasks import make_task


@pytest.fixture(scope="module")
def env():
    e = SteerEnv(make_task("put", ["carrot", "green_block"], "plate"), image_size=128)
    e.reset(seed=0)
    yield e
    e.close()


def test_project_unproject_round_trip(env):
    rng = np.random.default_rng(0)
    pts = np.column_stack(
        [rng.uniform(0.2, 0.42, 50), rng.uniform(-0.15, 0.2, 50), rng.uniform(0.0, 0.1, 50)]
    )
    uv = env.project(pts)
    assert np.all((uv >= 0) & (uv < 256)), "the workspace is in view"
    assert np.allclose(env.unproject(uv, z=pts[:, 2]), pts, atol=1e-9)
    depth = -((pts - env.camera.pos) @ env.camera.mat)[:, 2]
    assert np.allclose(env.unproject(uv, depth=depth), pts, atol=1e-9)


def test_projection_matches_rendered_segmentation(env):
    seg = env.segmentation()
    priv = env.privileged()
    for k, name in enumerate(priv["object_names"]):
        rows, cols = np.nonzero(seg == k)
        centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5]) * 256 / env.image_size
        assert np.linalg.norm(centroid - env.project(priv["object_pos"][k])[0]) < 8, name
        x0, y0, x1, y1 = priv["object_boxes"][k]
        px, py = priv["object_pixels"][k]
        assert x0 <= px <= x1 and y0 <= py <= y1, name


def test_camera_directions_follow_bridge():
    # +x (forward) moves up-right, +y (left) moves left in the image
    e = SteerEnv(make_task("reach", ["carrot"]), render=False)
    base = e.project([0.3, 0.0, 0.0])[0]
    fwd, left = e.project([0.4, 0.0, 0.0])[0], e.project([0.3, 0.1, 0.0])[0]
    assert fwd[0] > base[0] and fwd[1] < base[1]
    assert left[0] < base[0]
    e.close()


def test_bad_inputs_raise():
    e = SteerEnv(make_task("reach", ["carrot"]), render=False)
    with pytest.raises(ValueError, match="shape"):
        e.project(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="exactly one"):
        e.unproject(np.zeros((1, 2)))
    assert to_pixels([[300.0, -5.0]]).tolist() == [[255, 0]]
    e.close()
