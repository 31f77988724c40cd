"""Learning which abstraction to use: affordance data from rollouts, a contextual bandit over
steering styles.

The paper leaves open how a high level could learn when each steering style works
("rollouts would allow models to elucidate when each steering style is effective"). Here:
`collect_affordances` tries every style from seeded states and records whether the
subtask then got done; `StyleChooser` learns, per `Situation`, which style to use
(Beta posteriors backing off to coarser situations, Thompson sampling online); the
scripted oracle, the offline in-context planner and the learned reasoner take it as
``chooser`` (by name: ``oracle:learned=<chooser.json>``); `affordance_experiment`
compares it with their hand-written rules. ``steerlab learn-affordances`` = `cli_main`.

Taught in notebook 07_learning_which_abstraction.
"""

from steerlab.affordance.chooser import ARMS, ChooserError, StyleChooser
from steerlab.affordance.cli import cli_main
from steerlab.affordance.experiment import (
    CONTROLLERS,
    PAPER_PATTERN,
    affordance_experiment,
    bar_data,
    compare,
    format_report,
    heatmap_data,
    paper_pattern,
)
from steerlab.affordance.learning import (
    REFERENCES,
    choice_values,
    improve_online,
    learning_curve,
    split_rows,
)
from steerlab.affordance.plots import heatmap, learning_curve_figure
from steerlab.affordance.rollouts import (
    STATE_SEED,
    AffordanceDataError,
    StateSpec,
    collect_affordances,
    make_states,
    read_affordances,
    run_state,
    trial_settings,
    trials,
)
from steerlab.affordance.situation import FLAGS, Situation, context_label, known, observe, skill_of
from steerlab.affordance.synthetic import paper_rates, synthetic_online, synthetic_trials

__all__ = [
    "ARMS",
    "STATE_SEED",
    "AffordanceDataError",
    "CONTROLLERS",
    "ChooserError",
    "FLAGS",
    "PAPER_PATTERN",
    "REFERENCES",
    "Situation",
    "StateSpec",
    "StyleChooser",
    "affordance_experiment",
    "bar_data",
    "choice_values",
    "cli_main",
    "collect_affordances",
    "compare",
    "context_label",
    "format_report",
    "heatmap",
    "heatmap_data",
    "improve_online",
    "known",
    "learning_curve",
    "learning_curve_figure",
    "make_states",
    "observe",
    "paper_pattern",
    "read_affordances",
    "paper_rates",
    "run_state",
    "skill_of",
    "split_rows",
    "synthetic_online",
    "synthetic_trials",
    "trial_settings",
    "trials",
]
