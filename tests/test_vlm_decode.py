"""`Stepper`, the fast one-token decoder, gives the logits of the modules' cached decode of the
whole prefix bit for bit, so greedy and sampled answers cannot change with it."""

import pytest
import torch

from steerlab.policy.tokens import COORD_OFFSET
from steerlab.vlm import TinyVLM, TinyVLMConfig
from steerlab.vlm.decode import Stepper


def net(ground: bool, use_state: bool) -> TinyVLM:
    torch.manual_seed(0)
    cfg = TinyVLMConfig(300, 20, 6, 32, dim=32, heads=4, layers=2, channels=(8, 16, 16),
                        ground=ground, use_state=use_state)  # fmt: skip
    return TinyVLM(cfg).eval()


@pytest.mark.parametrize("ground, use_state, B", [(True, False, 3), (False, True, 1)])
def test_each_step_gives_the_modules_logits_bit_for_bit(ground, use_state, B):
    model, g = net(ground, use_state), torch.Generator().manual_seed(1)
    L = model.cfg.max_len
    images = torch.rand(B, 3, 32, 32, generator=g)
    prompts = torch.randint(COORD_OFFSET + 256, 300, (B, 6), generator=g)
    prompts[-1, 4:] = 0  # a padded prompt: the memory mask matters
    states = torch.rand(B, 7, generator=g) if use_state else None
    # words, coordinates in runs of odd and even length (the x / y roles), padding
    seq = torch.randint(COORD_OFFSET + 256, 300, (B, L), generator=g)
    seq[:, 3:6] = torch.randint(COORD_OFFSET, COORD_OFFSET + 256, (B, 3), generator=g)
    seq[-1, 8:11] = COORD_OFFSET + 5
    seq[0, 14:] = 0  # a row that ended (greedy pads it)
    with torch.inference_mode():
        encoded = model.encode(images, prompts, states)
        stepper = Stepper(model, *encoded, seq[:, :2])
        caches = [{} for _ in model.layers]
        kv = [layer.memory(encoded[0]) for layer in model.layers]
        x = model.embed_tokens(seq[:, :2])
        want = model.decode(x, kv, encoded[1], encoded[2], caches)[:, -1]
        assert torch.equal(stepper.logits, want)
        for t in range(2, L):
            x = model.embed_tokens(seq[:, : t + 1])[:, -1:]
            want = model.decode(x, kv, encoded[1], encoded[2], caches)[:, -1]
            assert torch.equal(stepper.step(seq[:, t]), want), f"step {t}"
        with pytest.raises(ValueError, match="full"):
            stepper.step(seq[:, 0])


def test_a_network_in_training_mode_is_refused():
    model = net(True, False).train()
    images, prompts = torch.rand(1, 3, 32, 32), torch.full((1, 6), 290)
    with pytest.raises(ValueError, match="eval mode"):
        Stepper(model, *model.encode(images, prompts), torch.ones(1, 1, dtype=torch.long))
