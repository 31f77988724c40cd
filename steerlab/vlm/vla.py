"""A policy that starts from the tiny VLM: the VLA recipe (pretrained VLM + action head).

The paper's flat baseline, OpenVLA, is a pretrained VLM fine-tuned to actions. Ours is a
`steerlab.policy.SteerablePolicyNet` whose image trunk and text encoder are the VLM's before
training (``steerlab train --init VLM_CKPT``): `vla_model_fields` gives the `ModelConfig` sizes
that make the two fit, `VLAStart` copies the weights into a fresh policy network.

What is copied: the FiLM image trunk (``stem``, ``blocks.0..``) and the prompt encoder
(``task.*`` of `TinyVLM`, ``text.*`` of the policy; the two share `CommandEncoder` and
`FiLMTrunk`, so the trunk is conditioned on the pooled text as in the VLM). After the VLM's
last block the policy adds two fresh stride-2 blocks (`EXTRA_CHANNELS`), down to the 4 x 4 grid
its head flattens, then its own keypoints, geometry and action head, all fresh.

The vocabularies do not share ids: both cut text with `steerlab.policy.split_command` and
give the padding, ``<unk>`` and the 256 coordinates the same ids, but the policy numbers its
words in sorted order and the VLM in its own. The policy's words are the robot data's and the
VLM's (``words``, as the reasoner's vocabulary extends the VLM's), so a held-out object's name,
which no demonstration says, reaches the policy with the embedding the VLM learned for it (a
policy from scratch reads it as ``<unk>``). The embedding rows are copied by word; a word only
the robot data has (``stack``: no web question says it) keeps its fresh row. The position rows
are copied as far as the VLM's prompt is long.
"""

from __future__ import annotations

import dataclasses
import os

import torch

from steerlab.io import file_digest
from steerlab.policy import CommandTokenizer, SteerablePolicyNet, TrainConfig
from steerlab.policy.tokens import COORD_OFFSET, NUM_COORDS
from steerlab.vlm.checkpoint import KIND, load_vlm_checkpoint
from steerlab.vlm.model import TinyVLM, TinyVLMConfig
from steerlab.vlm.vocab import MARKERS, VLMVocab

#: widths of the fresh stride-2 blocks after the VLM's trunk (the policy's own last widths)
EXTRA_CHANNELS = (128, 128)
#: the policy's text encoder and the VLM's prompt encoder (`TinyVLM.task`)
TEXT, PROMPT = "text.", "task."
EMBED = "embed.weight"


def vla_model_fields(cfg: TinyVLMConfig) -> dict:
    """The `steerlab.policy.ModelConfig` fields a policy needs to start from a VLM of ``cfg``:
    its text width, depth and heads, its trunk widths and strides, then `EXTRA_CHANNELS`."""
    return {
        "text_dim": cfg.dim,
        "text_layers": cfg.task_layers,
        "text_heads": cfg.heads,
        "channels": [*cfg.channels, *EXTRA_CHANNELS],
        "strides": [*cfg.strides, *(2 for _ in EXTRA_CHANNELS)],
    }


def _plain(value):
    """A config value as JSON reads it back: tuples as lists."""
    return list(value) if isinstance(value, tuple) else value


class VLAStart:
    """The VLM checkpoint at ``path``, ready to start policies from.

    Raises `steerlab.policy.CheckpointError` (naming the expected kind ``steerlab.vlm``) for a
    file that is not a VLM checkpoint of this version, FileNotFoundError for none.
    ``model_fields``: as `vla_model_fields`; ``image_size``: the VLM's input side; ``words``:
    the VLM's words (not its markers), for the policy's tokenizer.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = str(path)
        _, self.vlm, self.vocab = load_vlm_checkpoint(path)
        self.digest = file_digest(path)
        self.model_fields = vla_model_fields(self.vlm.cfg)
        self.image_size = self.vlm.cfg.image_size
        self.words = [w for w in self.vocab.words if w not in MARKERS]

    def config(self, cfg: TrainConfig) -> TrainConfig:
        """``cfg`` with ``init`` this file and ``model`` holding `model_fields`; ValueError if
        ``cfg`` asks for another image size or other sizes of those fields."""
        clash = {k: v for k, v in cfg.model.items() if k in self.model_fields}
        clash = {k: v for k, v in clash.items() if _plain(v) != self.model_fields[k]}
        if cfg.image_size != self.image_size:
            clash["image_size"] = cfg.image_size
        if clash:
            fixed = {**self.model_fields, "image_size": self.image_size}
            raise ValueError(
                f"--init {self.path!r}: the VLM fixes "
                + ", ".join(f"{k} to {fixed[k]!r} (got {v!r})" for k, v in clash.items())
            )
        model = {**cfg.model, **self.model_fields}
        return dataclasses.replace(cfg, init=self.path, model=model)

    def __call__(self, net: SteerablePolicyNet, tokenizer: CommandTokenizer) -> dict:
        """Copy the VLM's trunk and text encoder into ``net`` (whose words are ``tokenizer``'s);
        returns what was done (path, digest, tensors copied, words left fresh) for the
        checkpoint's ``info``. ValueError if ``net`` lacks the sizes of `model_fields`."""
        return {
            "path": self.path,
            "kind": KIND,
            "digest": self.digest,
            **copy_vlm_encoders(net, tokenizer, self.vlm, self.vocab),
        }


def copy_vlm_encoders(
    net: SteerablePolicyNet, tokenizer: CommandTokenizer, vlm: TinyVLM, vocab: VLMVocab
) -> dict:
    """Copy ``vlm``'s image trunk and prompt encoder into ``net`` in place (see the module
    docstring); returns ``{"copied": tensors copied, "fresh_words": policy words the VLM lacks,
    "position_rows": text positions copied}``. ValueError naming the tensor on a shape misfit."""
    own, theirs = net.state_dict(), vlm.state_dict()
    pairs = {name: name for name in theirs if name.startswith(("stem.", "blocks."))}
    pairs.update({TEXT + n.removeprefix(PROMPT): n for n in theirs if n.startswith(PROMPT)})
    known = set(vocab.tokenizer.words)
    fresh = [w for w in tokenizer.words if w not in known]
    rows = 0
    with torch.no_grad():
        for mine, name in pairs.items():
            target, value = own.get(mine), theirs[name]
            if target is None:
                raise ValueError(f"the policy has no {mine} for the VLM's {name}")
            if mine == TEXT + EMBED:
                shared = COORD_OFFSET + NUM_COORDS  # padding, <unk>, the coordinates
                target[:shared] = value[:shared]
                for word in tokenizer.words:
                    if word not in fresh:
                        target[tokenizer.token_id(word)] = value[vocab.tokenizer.token_id(word)]
            elif mine == TEXT + "pos" and value.shape[1:] == target.shape[1:]:
                rows = min(len(value), len(target))
                target[:rows] = value[:rows]
            elif value.shape != target.shape:
                raise ValueError(
                    f"VLM {name} has shape {tuple(value.shape)}, the policy's {mine} "
                    f"{tuple(target.shape)}: build the policy with vla_model_fields"
                )
            else:
                target.copy_(value)
    return {"copied": len(pairs), "fresh_words": fresh, "position_rows": rows}
