"""`PretrainedVLM`: a loaded tiny VLM that answers questions about camera images.

It reads what the corpus was rendered as: a square RGB image of the camera's render side
(`steerlab.vlm.scenes.RENDER_SIZE`, `SteerEnv`'s default) or already at the network's input
side; any other size is refused (ValueError naming both), as is a question longer than the
network's prompt (`TinyVLMConfig.task_len`). Besides free answers (`ask`) it offers what a
planner's perception needs: a point on a named object, whether one is on another.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch

from steerlab.commands.lexer import tokenize
from steerlab.policy import prepare_images
from steerlab.vlm.checkpoint import load_vlm_checkpoint
from steerlab.vlm.decode import greedy, point_template
from steerlab.vlm.model import TinyVLM
from steerlab.vlm.questions import YES, point_question
from steerlab.vlm.vocab import VLMVocab


class PretrainedVLM:
    """A tiny VLM, its vocabulary and the render side its corpus used (``render_size``)."""

    def __init__(self, net: TinyVLM, vocab: VLMVocab, render_size: int, path: str = ""):
        self.net, self.vocab, self.render_size, self.path = net.eval(), vocab, render_size, path

    @classmethod
    def load(cls, path: str | os.PathLike) -> PretrainedVLM:
        """Load a checkpoint written by `pretrain_vlm`; raises `CheckpointError` or
        FileNotFoundError."""
        ckpt, net, vocab = load_vlm_checkpoint(path)
        return cls(net, vocab, int(ckpt["corpus"]["render_size"]), str(path))

    def images(self, images: Sequence[np.ndarray] | np.ndarray) -> torch.Tensor:
        """``(B, 3, S, S)`` float network input of ``(H, W, 3)`` uint8 images, each
        ``render_size`` or the network's input side square; ValueError otherwise."""
        sides = (self.render_size, self.net.cfg.image_size)
        out = []
        for image in images:
            image = np.asarray(image)
            if image.dtype != np.uint8 or image.shape not in ((s, s, 3) for s in sides):
                raise ValueError(
                    f"image must be ({sides[0]}, {sides[0]}, 3) uint8 (the camera render this VLM "
                    f"was pretrained on) or ({sides[1]}, {sides[1]}, 3), got {image.dtype} "
                    f"{image.shape}"
                )
            out.append(prepare_images(image, self.net.cfg.image_size))
        return torch.cat(out).float().div_(255.0)

    def prompts(self, questions: Sequence[str]) -> torch.Tensor:
        """``(B, task_len)`` ids; ValueError for a question longer than the network reads."""
        return torch.as_tensor(
            np.stack([self.vocab.encode_prompt(q, self.net.cfg.task_len) for q in questions])
        )

    def ask_batch(self, images, questions: Sequence[str]) -> list[str]:
        """Free greedy answers, one per (image, question)."""
        rows = greedy(self.net, self.vocab, self.images(images), self.prompts(questions))
        return [self.vocab.text(r) for r in rows]

    def point_batch(self, images, questions: Sequence[str]) -> list[tuple[int, int]]:
        """``[x, y]`` answers (0..255 pixel frame), decoded along the point grammar."""
        template = point_template(self.vocab)
        rows = greedy(self.net, self.vocab, self.images(images), self.prompts(questions), template)
        points = []
        for r in rows:
            (token,) = [t for t in tokenize(self.vocab.text(r)) if t.kind == "point"]
            points.append(tuple(token.value))
        return points

    def ask(self, image: np.ndarray, question: str) -> str:
        """The answer to one question about one image."""
        return self.ask_batch([image], [question])[0]

    def point(self, image: np.ndarray, phrase: str) -> tuple[int, int]:
        """Where the object ``phrase`` ("hammer") is: ``(x, y)`` in the 0..255 pixel frame."""
        return self.point_batch([image], [point_question(phrase)])[0]

    def is_on(self, image: np.ndarray, thing: str, support: str, prep: str = "on") -> bool:
        """Whether ``thing`` rests on (``prep="in"``: in) ``support``."""
        return self.ask(image, f"is the {thing} {prep} the {support}?") == YES
