"""The learned embodied reasoner: (image, task) -> ``RATIONALE: … COMMAND: …``, its ablation and the Table-I experiment.

Importing this package registers the high level ``"reasoner:<checkpoint>"`` with
`steerlab.control.make_high_level`.

Taught in notebook 05_embodied_reasoner.
"""

from steerlab.control import register as _register
from steerlab.reasoner.checkpoint import load_reasoner_checkpoint, save_reasoner
from steerlab.reasoner.data import ReasonerDataset, ReasonerFrames, collect_reasoner_frames
from steerlab.reasoner.decode import CommandTrie, Decoded, command_templates, generate
from steerlab.reasoner.high_level import (
    STAT_KEYS,
    Reasoner,
    ReasonerHighLevel,
    build_reasoner_high_level,
)
from steerlab.reasoner.model import ReasonerNet, ReasonerNetConfig
from steerlab.reasoner.show import answers_figure, command_marks
from steerlab.reasoner.text import (
    ReasonerOutputError,
    ReasonerVocab,
    detokenize,
    format_output,
    split_output,
)
from steerlab.reasoner.training import ReasonerConfig, token_loss, train_reasoner

_register("reasoner", build_reasoner_high_level)

_EXPERIMENT = (
    "CONTROLLER_LABELS",
    "PAPER_AGGREGATE",
    "available_splits",
    "controllers",
    "format_table",
    "reasoner_experiment",
)


def __getattr__(name: str):
    """The experiment's names load on first use, so ``python -m steerlab.reasoner.experiment`` runs cleanly."""
    if name in _EXPERIMENT:
        from steerlab.reasoner import experiment

        return getattr(experiment, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CONTROLLER_LABELS",
    "PAPER_AGGREGATE",
    "answers_figure",
    "available_splits",
    "command_marks",
    "controllers",
    "format_table",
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
