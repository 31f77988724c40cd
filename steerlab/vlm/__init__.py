"""A tiny vision-language model, pretrained on a procedural web corpus: the reasoner's start.

The corpus (`build_corpus`) renders seeded scenes of every catalogue kind, the four held-out
kinds and the web-only ones included, and asks the questions VLMs are pretrained on (point,
is X on Y, count). `TinyVLM` reads an image and a prompt and writes text;
`pretrain_vlm` trains it (``steerlab pretrain-vlm``), `evaluate_vlm` measures its pointing and
answers on evaluation scenes (``steerlab eval-vlm``), and `PretrainedVLM` answers questions.
The embodied reasoner (`steerlab.reasoner`) is this network fine-tuned on robot data.
"""

from steerlab.vlm.answerer import PretrainedVLM
from steerlab.vlm.checkpoint import load_vlm_checkpoint, save_vlm
from steerlab.vlm.corpus import (
    EVAL_SEED,
    TRAIN_SEED,
    Corpus,
    build_corpus,
    cached_corpus,
    read_corpus,
    save_corpus,
    scene_seeds,
)
from steerlab.vlm.decode import greedy, point_template
from steerlab.vlm.evaluation import HIT_PX, evaluate_vlm, vlm_results
from steerlab.vlm.lexicon import GROUPS, KINDS, KindWords, group_of
from steerlab.vlm.model import TinyVLM, TinyVLMConfig
from steerlab.vlm.questions import QA, QUESTION_KINDS, point_question, scene_questions
from steerlab.vlm.scenes import RENDER_SIZE, Scene, SceneObject, SceneRenderer
from steerlab.vlm.training import VLMConfig, pretrain_vlm, token_loss
from steerlab.vlm.vocab import VLMVocab

__all__ = [
    "EVAL_SEED",
    "GROUPS",
    "HIT_PX",
    "KINDS",
    "QA",
    "QUESTION_KINDS",
    "RENDER_SIZE",
    "TRAIN_SEED",
    "Corpus",
    "KindWords",
    "PretrainedVLM",
    "Scene",
    "SceneObject",
    "SceneRenderer",
    "TinyVLM",
    "TinyVLMConfig",
    "VLMConfig",
    "VLMVocab",
    "build_corpus",
    "cached_corpus",
    "evaluate_vlm",
    "greedy",
    "group_of",
    "load_vlm_checkpoint",
    "point_question",
    "point_template",
    "pretrain_vlm",
    "read_corpus",
    "save_corpus",
    "save_vlm",
    "scene_questions",
    "scene_seeds",
    "token_loss",
    "vlm_results",
]
