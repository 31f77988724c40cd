"""The learned embodied reasoner: (image, task) -> ``RATIONALE: … COMMAND: …``, its ablation and the
Table-I experiment.

Its high level is ``"reasoner:<checkpoint>"`` in `steerlab.control.make_high_level`.

Taught in notebook 05_embodied_reasoner.
"""

from steerlab.reasoner.checkpoint import load_reasoner_checkpoint, save_reasoner
from steerlab.reasoner.data import ReasonerDataset, ReasonerFrames, collect_reasoner_frames
from steerlab.reasoner.decode import CommandTrie, Decoded, command_templates, generate
from steerlab.reasoner.experiment import (
    CONTROLLER_LABELS,
    PAPER_AGGREGATE,
    available_splits,
    controllers,
    format_table,
    reasoner_experiment,
)
from steerlab.reasoner.high_level import (
    STAT_KEYS,
    Reasoner,
    ReasonerHighLevel,
    build_reasoner_high_level,
)
from steerlab.reasoner.model import ReasonerNet, ReasonerNetConfig
from steerlab.reasoner.show import answers_figure, command_marks, held_out_scene, pointed_pixels
from steerlab.reasoner.text import (
    ReasonerOutputError,
    ReasonerVocab,
    detokenize,
    format_output,
    split_output,
)
from steerlab.reasoner.training import ReasonerConfig, token_loss, train_reasoner

__all__ = [
    "CONTROLLER_LABELS",
    "PAPER_AGGREGATE",
    "answers_figure",
    "available_splits",
    "command_marks",
    "controllers",
    "format_table",
    "held_out_scene",
    "pointed_pixels",
    "reasoner_experiment",
    "CommandTrie",
    "Decoded",
    "Reasoner",
    "ReasonerConfig",
    "ReasonerDataset",
    "ReasonerFrames",
    "ReasonerHighLevel",
    "ReasonerNet",
    "ReasonerNetConfig",
    "ReasonerOutputError",
    "ReasonerVocab",
    "STAT_KEYS",
    "build_reasoner_high_level",
    "collect_reasoner_frames",
    "command_templates",
    "detokenize",
    "format_output",
    "generate",
    "load_reasoner_checkpoint",
    "save_reasoner",
    "split_output",
    "token_loss",
    "train_reasoner",
]
