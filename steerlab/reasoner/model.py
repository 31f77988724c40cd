"""The tiny embodied reasoner: the tiny VLM (`steerlab.vlm.TinyVLM`) on image, task and state.

The reasoner is the VLM's network with the robot's 7-D state as one more input, so it can start
from the pretrained VLM's weights (`steerlab.reasoner.ReasonerConfig.init`) or from scratch.
Its prompt is the task text; its targets the ``RATIONALE: … COMMAND: …`` tokens of
`steerlab.reasoner.ReasonerVocab`.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

from dataclasses import dataclass

from steerlab.vlm.model import TinyVLM, TinyVLMConfig


@dataclass
class ReasonerNetConfig(TinyVLMConfig):
    """Sizes of `ReasonerNet`: those of `TinyVLMConfig`, conditioned on the state by default.

    use_state: condition on the 7-D state [x, y, z, roll, pitch, yaw, gripper] too. The
    paper's 7B reasoner reads progress from pixels; ours, trained for minutes on 64-px
    frames, learned to ignore the image and wrote the same rationale at every step
    (notebook 05), while the gripper's height and opening make progress legible.
    ground: the VLM's grounding head; off by default (the reasoner trained from scratch as
    shipped), on in a reasoner fine-tuned from the VLM (whose architecture it takes).
    """

    use_state: bool = True
    ground: bool = False


class ReasonerNet(TinyVLM):
    """``(images (B,3,S,S) float in [0,1], tasks (B,Lt), tokens (B,T)[, states (B,7)])
    -> logits (B, T, V)``: a `TinyVLM` of a `ReasonerNetConfig`."""
