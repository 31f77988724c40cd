"""The learned reasoner asks a chooser which style to use: the same rationale, a command of the
chosen style.

The reasoner's constrained decoder walks a prefix tree of command templates. Split by
style (`style_tries`), the tree of one style makes the decoder write a command of that
style and no other; greedy decoding writes the same rationale whatever tree the command
part walks. `restyle` reads the situation off the reasoner's first answer (the skill
its command names, the object the task names, the style of its previous command; the
reasoner keeps no record of progress, so it never counts as stalled), asks the chooser,
and if the chooser prefers another style decodes again in that style.

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import dataclasses
import weakref

import torch

from steerlab.affordance.situation import skill_of
from steerlab.commands import parse, style_of
from steerlab.policy.tokens import COORD_OFFSET
from steerlab.reasoner.decode import WILDCARD, CommandTrie

_TRIES: weakref.WeakKeyDictionary[CommandTrie, dict] = weakref.WeakKeyDictionary()


def _templates(node: dict, prefix: tuple = ()):
    """Every root-to-``<eos>`` path of a trie node (token ids, `WILDCARD` for coordinates)."""
    for token, child in node.items():
        if child:
            yield from _templates(child, (*prefix, token))
        else:
            yield (*prefix, token)


def style_tries(reasoner) -> dict[str, CommandTrie]:
    """``{style: CommandTrie}``: the reasoner's command templates split by the style they parse as
    (cached)."""
    if reasoner.trie not in _TRIES:
        groups: dict[str, list[tuple]] = {}
        for row in _templates(reasoner.trie.root):
            ids = [COORD_OFFSET if t == WILDCARD else t for t in row[:-1]]
            groups.setdefault(style_of(parse(reasoner.vocab.text(ids))), []).append(row)
        tries = {}
        for style, rows in groups.items():
            table = torch.zeros(len(rows), max(map(len, rows)), dtype=torch.int32)
            for k, row in enumerate(rows):
                table[k, : len(row)] = torch.tensor(row, dtype=torch.int32)
            tries[style] = CommandTrie(table, reasoner.trie.eos)
        _TRIES[reasoner.trie] = tries
    return _TRIES[reasoner.trie]


def restyle(high, answer, command: str, image, state=None):
    """(answer, command) in the style ``high.chooser`` ranks first for this situation, among the
    styles the reasoner can write; the given pair when it already has that style or the new answer
    fails the checks."""
    tries = style_tries(high.reasoner)
    last = style_of(parse(high.log[-1]["command"])) if high.log else None
    env = high.env
    ranked = high.chooser.rank_for(
        env, skill_of(command), env.task.objects[0], 0, last, allowed=list(tries)
    )
    if style_of(parse(command)) == ranked[0]:
        return answer, command
    other = dataclasses.replace(high.reasoner, trie=tries[ranked[0]]).answer(
        image, high.task, state
    )
    checked = high.check(other.text)
    return (other, checked) if checked is not None else (answer, command)
