"""`Policy`: acting on images and command text, the grammar gate, batches."""

import numpy as np
import pytest
import torch

from steerlab.policy import (
    ActionTokenizer,
    CommandTokenizer,
    ModelConfig,
    Policy,
    SteerablePolicyNet,
)

POOL = ["reach the red block", "move left", "grasp the object at [10, 20]"]


class Rejected(ValueError):
    pass


def strict_parse(text):
    if "banana" in text:
        raise Rejected(f"cannot parse {text!r}: unexpected word 'banana'")
    return text


def make_policy(use_state=False, parse=strict_parse, temperature=0.0, arm="draw"):
    torch.manual_seed(0)
    tok = CommandTokenizer.from_texts(POOL)
    cfg = ModelConfig(
        vocab_size=tok.vocab_size,
        max_len=tok.max_len,
        image_size=32,
        use_state=use_state,
        use_camera=use_state,
        use_grasp_axis=use_state,
    )
    actions = np.random.default_rng(0).uniform(-0.05, 0.05, size=(100, 7))
    return Policy(
        SteerablePolicyNet(cfg),
        tok,
        ActionTokenizer.fit(actions),
        parse=parse,
        temperature=temperature,
        arm=arm,
    )


IMAGE = np.random.default_rng(1).integers(0, 256, size=(48, 64, 3), dtype=np.uint8)


def test_act_returns_a_decoded_action():
    policy = make_policy()
    action = policy.act(IMAGE, "move left")
    assert action.shape == (7,) and action.dtype == np.float32
    assert action[6] in (0.0, 1.0)
    q01, q99 = policy.action_tokenizer.q01, policy.action_tokenizer.q99
    assert np.all(action[:6] >= q01) and np.all(action[:6] <= q99)
    probs = policy.probabilities(IMAGE, "move left")
    assert probs.shape == (7, 256)
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
    policy.reset()
    np.testing.assert_array_equal(policy.act(IMAGE, "move left"), action)


def test_greedy_picks_the_arg_max_and_sampling_follows_the_distribution():
    greedy = make_policy()
    logits = greedy.logits_batch(IMAGE[None], ["move left"])[0]
    np.testing.assert_array_equal(
        greedy.act(IMAGE, "move left"),
        greedy.action_tokenizer.decode(logits.argmax(-1).numpy()[None])[0],
    )
    policy = make_policy(temperature=1.0)
    n = 400
    inputs = policy.network_inputs(np.repeat(IMAGE[None], n, 0), ["move left"] * n, None, None)
    bins = policy.model.sample(
        *inputs[:4], temperature=1.0, generator=torch.Generator().manual_seed(0)
    )
    first = policy.model.cfg.decision_order[
        0
    ]  # the first decision's distribution is the greedy path's
    p = torch.softmax(logits[first], -1)
    top = int(p.argmax())
    share = float((bins[:, first] == top).float().mean())
    assert abs(share - float(p[top])) < 4 * (float(p[top]) * (1 - float(p[top])) / n) ** 0.5 + 1e-3
    assert len(set(bins[:, 0].tolist())) > 1  # draws differ
    with pytest.raises(ValueError, match="temperature"):
        make_policy(temperature=-1.0)


def test_mean_arm_takes_each_distributions_mean_bin_and_draws_the_gripper():
    policy = make_policy(temperature=1.0, arm="mean")
    n = 200
    inputs = policy.network_inputs(np.repeat(IMAGE[None], n, 0), ["move left"] * n, None, None)
    with torch.no_grad():
        feats = policy.model.features(*inputs[:2], None, inputs[3])[0]
        logits, bins = policy.model.head.decode(
            feats, 1.0, torch.Generator().manual_seed(0), arm="mean"
        )
    expected = torch.softmax(logits[:, :6], -1) @ torch.arange(
        256, dtype=torch.float32
    )  # along the picks made
    np.testing.assert_array_equal(bins[:, :6].numpy(), expected.round().long().numpy())
    p_open = torch.softmax(logits[:, 6], -1)[:, 128:].sum(-1)
    assert (
        0.02 < float(p_open.mean()) < 0.98 and len(set(bins[:, 6].tolist())) > 1
    )  # the gripper is still drawn
    greedy = policy.model.head.decode(feats[:1], 0.0, arm="mean")
    assert int(greedy[1][0, 6]) == int(greedy[0][0, 6].argmax())
    with pytest.raises(ValueError, match="arm"):
        make_policy(arm="median")
    with pytest.raises(ValueError, match="arm decoding"):
        policy.model.head.decode(feats, 1.0, arm="mode")


def test_sampled_episodes_repeat_under_the_same_seed():
    policy = make_policy(temperature=1.0)
    policy.reset(seed=5)
    run = [policy.act(IMAGE, "move left") for _ in range(4)]
    policy.reset(seed=5)
    np.testing.assert_array_equal(
        np.stack([policy.act(IMAGE, "move left") for _ in range(4)]), np.stack(run)
    )
    policy.reset(seed=6)
    assert not np.array_equal(
        np.stack([policy.act(IMAGE, "move left") for _ in range(4)]), np.stack(run)
    )


def test_batch_matches_single_steps():
    policy = make_policy()
    images = np.stack([IMAGE, IMAGE[::-1]])
    batch = policy.act_batch(images, ["move left", "reach the red block"])
    np.testing.assert_allclose(batch[0], policy.act(IMAGE, "move left"), atol=1e-6)
    policy.reset()  # act remembers its action; a batch starts every row at rest
    np.testing.assert_allclose(batch[1], policy.act(IMAGE[::-1], "reach the red block"), atol=1e-6)
    with pytest.raises(ValueError, match="2 images but 1 commands"):
        policy.act_batch(images, ["move left"])
    with pytest.raises(ValueError, match="sequence of str"):
        policy.act_batch(images, "move left")


def test_act_feeds_its_last_action_back_and_reset_forgets_it():
    policy = make_policy()
    first = policy.act(IMAGE, "move left")
    after = policy.logits_batch(IMAGE[None], ["move left"], last_actions=first[None])
    np.testing.assert_allclose(
        policy.probabilities(IMAGE, "move left"), torch.softmax(after[0], -1).numpy(), atol=1e-6
    )
    at_rest = policy.logits_batch(IMAGE[None], ["move left"])
    assert not torch.allclose(after, at_rest)  # the previous action is an input the network reads
    policy.reset()
    np.testing.assert_array_equal(policy.act(IMAGE, "move left"), first)
    policy.reset(last_action=first)
    np.testing.assert_allclose(
        policy.probabilities(IMAGE, "move left"), torch.softmax(after[0], -1).numpy(), atol=1e-6
    )
    with pytest.raises(ValueError, match="finite"):
        policy.reset(last_action=np.full(7, np.nan))
    with pytest.raises(ValueError, match="last_actions must be finite"):
        policy.act_batch(IMAGE[None], ["move left"], last_actions=np.zeros((1, 6)))


def test_unparseable_commands_are_rejected_with_the_grammars_message():
    policy = make_policy()
    with pytest.raises(Rejected, match="unexpected word 'banana'"):
        policy.act(IMAGE, "grasp the banana")


def test_unknown_words_that_parse_reach_the_model_as_unk():
    policy = make_policy(parse=lambda text: text)
    assert policy.act(IMAGE, "reach the purple zucchini").shape == (7,)


def test_state_policies_need_the_state():
    policy = make_policy(use_state=True)
    with pytest.raises(ValueError, match="takes the 7-D state"):
        policy.act(IMAGE, "move left")
    assert policy.act(IMAGE, "move left", state=np.zeros(7)).shape == (7,)


def test_bad_images_are_rejected():
    policy = make_policy()
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        policy.act(IMAGE[..., 0], "move left")
    with pytest.raises(ValueError, match="uint8"):
        policy.act(IMAGE.astype(np.float32), "move left")


def test_the_default_gate_is_the_command_grammar():
    commands = pytest.importorskip("steerlab.commands")
    if not hasattr(commands, "parse"):
        pytest.skip("steerlab.commands does not export parse yet")
    policy = make_policy(parse=None)
    with pytest.raises(commands.CommandSyntaxError):
        policy.act(IMAGE, "]] fly to the moon [[")
    assert policy.act(IMAGE, "move left").shape == (7,)


def test_keypoints_are_pixel_coordinates_of_the_three_landmarks():
    policy = make_policy()
    points = policy.keypoints(IMAGE, "move left")
    assert points.shape == (3, 2) and (points >= 0).all() and (points <= 255).all()
    with pytest.raises(Rejected):
        policy.keypoints(IMAGE, "grasp the banana")


def test_grounded_points_reach_the_head_for_point_commands_only():
    from steerlab.commands import parse

    plain, grounded = make_policy(parse=parse), make_policy(parse=parse)
    plain.ground_points, grounded.ground_points = False, True
    point = "grasp the object at [10, 20]"
    for command, moved in ((point, True), ("move left", False)):
        same = np.allclose(
            plain.probabilities(IMAGE, command), grounded.probabilities(IMAGE, command)
        )
        assert same != moved, command
    # what it reports is still its own estimate
    np.testing.assert_array_equal(plain.keypoints(IMAGE, point), grounded.keypoints(IMAGE, point))
