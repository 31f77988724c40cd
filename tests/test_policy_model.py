"""The policy network: size, shapes, command points and their image channels, conditioning."""

import numpy as np
import pytest
import torch

from steerlab.policy import CommandTokenizer, ModelConfig, SteerablePolicyNet, prepare_images
from steerlab.policy.model import command_points, coordinate_channels, grasp_axis, grasp_turn

TEXTS = [
    "put the carrot in the pot",
    "move along [0, 0], [255, 128], [64, 192] to the pot",
    "move left",
]


@pytest.fixture(scope="module")
def tok():
    return CommandTokenizer.from_texts(TEXTS)


def test_default_model_is_under_five_million_parameters(tok):
    model = SteerablePolicyNet(ModelConfig(vocab_size=tok.vocab_size + 2000, max_len=tok.max_len))
    assert 100_000 < model.num_parameters() <= 5_000_000


def test_output_shape_and_input_checks(tok):
    cfg = ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, image_size=32)
    model = SteerablePolicyNet(cfg)
    tokens = torch.as_tensor(tok.encode_batch(TEXTS))
    logits, points = model(
        torch.rand(3, 3, 32, 32),
        tokens,
        torch.zeros(3, 7),
        return_points=True,
        last_actions=torch.zeros(3, 7),
    )
    assert logits.shape == (3, 7, 256) and points.shape == (3, 3, 2) and points.abs().max() <= 1
    with pytest.raises(ValueError, match=r"images must be \(B, 3, 32, 32\)"):
        model(torch.rand(3, 3, 64, 64), tokens)
    with pytest.raises(ValueError, match="tokens must be"):
        model(torch.rand(2, 3, 32, 32), tokens)


def test_command_points_pair_coordinates_in_order(tok):
    tokens = torch.as_tensor(tok.encode_batch(TEXTS))
    points, valid = command_points(tokens, max_points=4)
    assert valid.tolist() == [[False] * 4, [True, True, True, False], [False] * 4]
    pix = ((points[1, :3] + 1) / 2 * 256 - 0.5).round()
    assert pix.tolist() == [[0, 0], [255, 128], [64, 192]]
    # more points than max_points: the extra ones are dropped, never written out of range
    points, valid = command_points(tokens, max_points=2)
    assert valid[1].tolist() == [True, True]


def test_point_channels_peak_where_the_command_points(tok):
    tokens = torch.as_tensor(tok.encode_batch(["grasp the carrot at [192, 64]", "move left"]))
    ch = coordinate_channels(tokens, size=32, max_points=4, sigma=0.05)
    assert ch.shape == (2, 4, 32, 32)
    row, col = divmod(int(ch[0, 2].argmax()), 32)
    assert (col, row) == (192 * 32 // 256, 64 * 32 // 256)
    assert ch[1, 2:].abs().max() == 0  # no points, no bumps
    assert ch[0, 0, 0, 0] < 0 < ch[0, 0, 0, -1]  # CoordConv x grows to the right
    assert ch[0, 1, 0, 0] < 0 < ch[0, 1, -1, 0]  # and y downwards


def test_trace_order_channel_brightens_along_the_trace(tok):
    tokens = torch.as_tensor(tok.encode_batch([TEXTS[1]]))
    ch = coordinate_channels(tokens, size=64, max_points=8, sigma=0.05)[0, 3]
    first, last = ch[0, 0].item(), ch[192 * 64 // 256, 64 * 64 // 256].item()
    assert first < last


def test_the_command_changes_the_output(tok):
    torch.manual_seed(0)
    model = SteerablePolicyNet(
        ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, image_size=32)
    ).eval()
    tokens = torch.as_tensor(tok.encode_batch(TEXTS))
    image = torch.rand(1, 3, 32, 32).expand(3, -1, -1, -1)
    logits = model(image, tokens, torch.zeros(3, 7), last_actions=torch.zeros(3, 7))
    assert not torch.allclose(logits[0], logits[2])


def test_the_image_only_variant_needs_no_state(tok):
    model = SteerablePolicyNet(
        ModelConfig(
            vocab_size=tok.vocab_size,
            max_len=tok.max_len,
            image_size=32,
            use_state=False,
            use_camera=False,
            use_grasp_axis=False,
            use_last_action=False,
        )
    )
    assert model(torch.rand(1, 3, 32, 32), torch.as_tensor(tok.encode_batch(TEXTS[:1]))).shape == (
        1,
        7,
        256,
    )


def test_image_size_must_fit_the_strides(tok):
    with pytest.raises(ValueError, match="not divisible by the total stride 16"):
        ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, image_size=40)


def test_state_input_is_required_when_configured(tok):
    model = SteerablePolicyNet(
        ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, image_size=32, use_state=True)
    )
    rng = np.random.default_rng(0)
    model.set_input_stats(rng.normal(size=(10, 7)), rng.normal(size=(10, 7)))
    tokens = torch.as_tensor(tok.encode_batch(TEXTS[:1]))
    with pytest.raises(ValueError, match="use_state=True"):
        model(torch.rand(1, 3, 32, 32), tokens, last_actions=torch.zeros(1, 7))
    with pytest.raises(ValueError, match="use_last_action=True"):
        model(torch.rand(1, 3, 32, 32), tokens, torch.zeros(1, 7))
    assert model(
        torch.rand(1, 3, 32, 32), tokens, torch.zeros(1, 7), last_actions=torch.zeros(1, 7)
    ).shape == (1, 7, 256)


def test_model_config_rejects_bad_sizes():
    with pytest.raises(ValueError, match="strides"):
        ModelConfig(vocab_size=600, max_len=8, channels=(8, 8), strides=(1, 1))
    with pytest.raises(ValueError, match="divisible"):
        ModelConfig(vocab_size=600, max_len=8, text_dim=30, text_heads=4)


def test_prepare_images_resizes_and_checks():
    img = np.zeros((128, 96, 3), np.uint8)
    img[:, 48:] = 255
    out = prepare_images(img, 32)
    assert out.shape == (1, 3, 32, 32) and out.dtype == torch.uint8
    assert out[0, 0, 5, 2] == 0 and out[0, 0, 5, 30] == 255
    same = np.full((2, 32, 32, 3), 7, np.uint8)
    assert torch.equal(prepare_images(same, 32), torch.full((2, 3, 32, 32), 7, dtype=torch.uint8))
    with pytest.raises(ValueError, match="uint8"):
        prepare_images(np.zeros((8, 8, 3), np.float32), 32)
    with pytest.raises(ValueError, match="shape"):
        prepare_images(np.zeros((8, 8), np.uint8), 32)


def test_action_dimensions_are_decoded_in_the_decision_order():
    from steerlab.policy.model import ActionHead

    torch.manual_seed(0)
    order = ModelConfig(vocab_size=400, max_len=8).decision_order
    assert order[0] == 6  # the gripper is decided first
    head = ActionHead(features=12, hidden=16, dropout=0.0, order=order).eval()
    feats = torch.randn(4, 12)
    greedy = head(feats)
    # the greedy path's logits are the teacher-forced logits of the greedy bins
    torch.testing.assert_close(head(feats, bins=greedy.argmax(-1)), greedy)
    # each dimension sees the bins decided before it, never those after it
    bins = torch.randint(0, 256, (4, 7))
    a = head(feats, bins=bins)
    for k, d in enumerate(order):
        changed = bins.clone()
        changed[:, d] = (changed[:, d] + 100) % 256
        b = head(feats, bins=changed)
        for j, e in enumerate(order):
            assert torch.allclose(a[:, e], b[:, e], atol=1e-5) == (j <= k), (d, e)
    with pytest.raises(ValueError, match="decision_order"):
        ModelConfig(vocab_size=400, max_len=8, decision_order=(0, 1, 2, 3, 4, 5, 5))


def test_lift_puts_keypoints_back_on_their_planes(tok):
    """The calibrated camera turns a keypoint into its position relative to the tool, in 10 cm
    units."""
    from steerlab.conventions import pixels_to_unit
    from steerlab.policy.model import KEYPOINT_HEIGHTS, RELATIVE_SCALE
    from steerlab.sim.scene import policy_camera

    model = SteerablePolicyNet(ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len))
    camera = policy_camera()
    world = np.array(
        [[0.0, 0.0, 0.0], [0.31, 0.05, KEYPOINT_HEIGHTS[0]], [0.25, -0.12, KEYPOINT_HEIGHTS[1]]]
    )
    pixels = camera.project(world) - 0.5  # continuous coordinates -> pixel-centre units
    tool = torch.tensor([[0.3, 0.0, 0.12]])
    rel = model.lift(pixels_to_unit(torch.tensor(pixels[None], dtype=torch.float32)), tool)[0].view(
        2, 3
    )
    expected = (world[1:] - tool.numpy()) / RELATIVE_SCALE
    np.testing.assert_allclose(rel.numpy(), expected, atol=1e-4)
    # a point at or above the horizon stays finite and clipped
    up = model.lift(torch.tensor([[[0.0, 0.0], [0.0, -1.0], [0.0, -3.0]]]), tool)
    assert torch.isfinite(up).all() and up.abs().max() <= 5.0


def test_set_camera_moves_the_lifted_points(tok):
    from steerlab.sim import Camera
    from steerlab.sim.scene import policy_camera

    model = SteerablePolicyNet(ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len))
    points, tool = torch.zeros(1, 3, 2), torch.zeros(1, 3)
    before = model.lift(points, tool)
    cam = policy_camera()
    model.set_camera(Camera(cam.pos + [0.05, 0.0, 0.0], cam.mat, cam.fovy, cam.fovx))
    np.testing.assert_allclose(
        (model.lift(points, tool) - before).view(2, 3)[:, 0].numpy(), 0.5, atol=1e-4
    )
    with pytest.raises(ValueError, match="use_camera needs use_state"):
        ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, use_state=False)


def test_head_points_replace_the_keypoints_the_head_reads_where_given(tok):
    cfg = ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, image_size=32)
    model = SteerablePolicyNet(cfg).eval()
    torch.nn.init.normal_(model.geometry[0].weight)  # make the keypoints matter to the output
    images, tokens = torch.rand(3, 3, 32, 32), torch.as_tensor(tok.encode_batch(TEXTS))
    args = dict(states=torch.zeros(3, 7), last_actions=torch.zeros(3, 7), return_points=True)
    own_logits, own = model(images, tokens, **args)
    none_given = torch.full((3, 3, 2), float("nan"))
    logits, points = model(images, tokens, head_points=none_given, **args)
    torch.testing.assert_close(logits, own_logits)
    torch.testing.assert_close(points, own)
    given = none_given.clone()
    given[0, 1] = torch.tensor([0.9, -0.9])  # row 0's object keypoint only
    logits, points = model(images, tokens, head_points=given, **args)
    torch.testing.assert_close(points, own)  # the returned keypoints stay the network's own
    assert not torch.allclose(logits[0], own_logits[0])
    torch.testing.assert_close(logits[1:], own_logits[1:])


def test_the_grasp_turn_lines_the_fingers_up_the_nearer_way():
    yaw = torch.tensor([0.0, 0.0, 0.0, 1.0, -1.5])
    target = torch.tensor([1.5, -1.5, 1.7, 1.0, 1.5])
    turn = grasp_turn(3.0 * grasp_axis(target), yaw)  # an axis of any length
    np.testing.assert_allclose(
        turn[:, 0].numpy(), [1.5, -1.5, 1.7 - np.pi, 0.0, 3.0 - np.pi], atol=1e-5
    )  # 1.7 rad one way is 1.44 the other; -1.5 and 1.5 are 0.14 apart across the tie
    np.testing.assert_allclose(turn[:, 1].numpy(), np.cos(2 * turn[:, 0].numpy()), atol=1e-5)


def test_the_grasp_axis_is_predicted_and_the_head_reads_a_given_one(tok):
    cfg = ModelConfig(
        vocab_size=tok.vocab_size, max_len=tok.max_len, image_size=32, use_grasp_axis=True
    )
    model = SteerablePolicyNet(cfg).eval()
    torch.nn.init.normal_(model.geometry[0].weight)
    images, tokens = torch.rand(3, 3, 32, 32), torch.as_tensor(tok.encode_batch(TEXTS))
    args = dict(states=torch.zeros(3, 7), last_actions=torch.zeros(3, 7), return_axis=True)
    logits, points, axis = model(images, tokens, **args)
    assert logits.shape == (3, 7, 256) and points.shape == (3, 3, 2) and axis.shape == (3, 2)
    given = torch.full((3, 2), float("nan"))
    given[0] = grasp_axis(torch.tensor([1.2]))[0]
    forced, _, own = model(images, tokens, head_axis=given, **args)
    torch.testing.assert_close(own, axis)  # the returned axis stays the network's own
    assert not torch.allclose(forced[0], logits[0])
    torch.testing.assert_close(forced[1:], logits[1:])
    plain = SteerablePolicyNet(
        ModelConfig(vocab_size=tok.vocab_size, max_len=tok.max_len, use_grasp_axis=False)
    )
    assert (
        plain(
            torch.rand(1, 3, 64, 64),
            tokens[:1],
            **{**args, "states": torch.zeros(1, 7), "last_actions": torch.zeros(1, 7)},
        )[2]
        is None
    )
    with pytest.raises(ValueError, match="use_grasp_axis needs use_state"):
        ModelConfig(
            vocab_size=tok.vocab_size,
            max_len=tok.max_len,
            use_state=False,
            use_camera=False,
            use_grasp_axis=True,
        )
