"""The shipped reasoners load and answer exactly as when they were trained: the figures below
were measured with the reasoner code before it became a `steerlab.vlm.TinyVLM` (commit
f41164a), so a refactor of the network that changed an output would fail here; the pair
fine-tuned from the shipped VLM started from that very file and reads held-out names."""

import numpy as np
import pytest
import torch

from steerlab.io import data_samples, file_digest
from steerlab.policy import prepare_images
from steerlab.reasoner import Reasoner, load_reasoner_checkpoint
from steerlab.sim.catalog import HELD_OUT_NAMES

TASKS = ("put the carrot in the pot", "put the mushroom on the towel")
STATE = np.array([0.3, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0], np.float32)
#: checkpoint -> (greedy answers to TASKS, sum and sum of |.| of the teacher-forced logits of
#: the last answer)
EXPECTED = {
    "reasoner": (
        (
            "RATIONALE: nothing is held yet; to put the carrot in the pot, the gripper must get "
            "to the carrot, which is to the right of it\nCOMMAND: move to the carrot at [122, 117]",
            "RATIONALE: nothing is held yet; to put the mushroom on the towel, the gripper must "
            "get to the mushroom, which is ahead and to the left of it\n"
            "COMMAND: move to the mushroom at [124, 117]",
        ),
        (-18996.1904, 32638.6954),
    ),
    "reasoner_noreason": (
        ("COMMAND: move the gripper to the carrot", "COMMAND: move the gripper to the mushroom"),
        (-5935.1816, 7602.4899),
    ),
}


@pytest.fixture
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_shipped_reasoners_answer_as_they_were_trained(name, one_thread):
    reasoner = Reasoner.load(data_samples() / "checkpoints" / f"{name}.pt")
    assert not reasoner.net.cfg.ground  # trained from scratch, no grounding head
    rng = np.random.default_rng(0)
    texts = []
    for task in TASKS:
        image = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
        decoded = reasoner.answer(image, task, STATE)
        texts.append(decoded.text)
    answers, (total, magnitude) = EXPECTED[name]
    assert tuple(texts) == answers
    net, vocab = reasoner.net, reasoner.vocab
    x = prepare_images(image, net.cfg.image_size).float() / 255
    tasks = torch.as_tensor(vocab.encode_task(task, net.cfg.task_len))[None]
    with torch.no_grad():
        logits = net(x, tasks, torch.tensor([decoded.tokens]), torch.as_tensor(STATE)[None])
    assert float(logits.double().sum()) == pytest.approx(total, abs=0.05)
    assert float(logits.double().abs().sum()) == pytest.approx(magnitude, abs=0.05)


@pytest.mark.parametrize("name", ["reasoner_vlm", "reasoner_vlm_noreason"])
def test_the_pair_fine_tuned_from_the_shipped_vlm_reads_held_out_names(name):
    path = data_samples() / "checkpoints" / f"{name}.pt"
    ckpt, net, vocab = load_reasoner_checkpoint(path)
    vlm = data_samples() / "checkpoints" / "vlm.pt"
    assert ckpt["info"]["init"]["digest"] == file_digest(vlm) and net.cfg.ground
    for held_out in HELD_OUT_NAMES:
        assert "<unk>" not in [vocab.piece(i) for i in vocab.ids(f"reach for the {held_out}")]


#: checkpoint -> greedy answers to TASKS, then one drawn at temperature 1.5 (seed 7) for the
#: last, as the decoder wrote them before `steerlab.vlm.decode.Stepper` (commit 5b65908)
DECODED = {
    "reasoner": (
        EXPECTED["reasoner"][0][0],
        EXPECTED["reasoner"][0][1],
        "RATIONALE: nothing is held yet; behind and the; to the mushroom lies to the right of the "
        "right of the robot brings it, the gripper can be carried to the mushroom, reach for the "
        "towel and to the mushroom is done is done; to the right of the corn is not part of the "
        "task\nCOMMAND: follow [181, 235], [117, 142], [100, 106], [17, 141]",
    ),
    "reasoner_vlm": (
        "RATIONALE: nothing is held yet; to put the carrot in the pot, the gripper must get to the "
        "carrot, which is ahead and to the left of it. the carrot is not part of the task\n"
        "COMMAND: move down",
        "RATIONALE: the gripper is empty and the mushroom lies ahead and to the left of it, so the "
        "robot first moves to the mushroom. the mushroom and the mushroom and the mushroom and "
        "the mushroom and the mushroom are not part of the task\n"
        "COMMAND: move the mushroom to the right of the towel",
        "RATIONALE: so far the robot has holds part but and over;, so part of move the task open, "
        "leaving the other, leaving the task asks for\n"
        "COMMAND: follow [41, 125], [30, 175] and close the gripper",
    ),
    "reasoner_vlm_noreason": (
        "COMMAND: move the gripper to the carrot",
        "COMMAND: move the gripper through [57, 106], [61, 106], [61, 106], [61, 106], [61, 106]",
        "COMMAND: go to the mushroom",
    ),
}


@pytest.mark.parametrize("name", sorted(DECODED))
def test_the_fast_decoder_answers_as_the_one_before_it(name, one_thread):
    reasoner = Reasoner.load(data_samples() / "checkpoints" / f"{name}.pt")
    rng = np.random.default_rng(0)
    texts = []
    for task in TASKS:
        image = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
        texts.append(reasoner.answer(image, task, STATE).text)
    drawn = reasoner.answer(image, task, STATE, torch.Generator().manual_seed(7), 1.5)
    assert (*texts, drawn.text) == DECODED[name]
    assert (drawn.grounded is None) == (not reasoner.net.cfg.ground)
