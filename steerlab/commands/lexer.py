"""Tokenizing steering-command text, with errors that point at a column.

A command is words, points ``[x, y]`` and commas, optionally ended by periods. The
lexer lowercases ASCII letters (so columns stay exact), reads each point as one token
holding two integers in 0..255 and rejects anything else with `CommandSyntaxError`,
whose message names the problem and the 1-based column where it is.

Taught in notebook 02_steering_commands.
"""

from __future__ import annotations

from typing import NamedTuple

from steerlab.conventions import COORD_MAX


class CommandSyntaxError(ValueError):
    """Command text is not in the grammar; the message says what is wrong and at which column."""

    def __init__(self, message: str, column: int | None = None):
        super().__init__(message)
        self.column = column


class Token(NamedTuple):
    """One token: ``kind`` is "word", "point" or "comma"; ``col`` is 1-based in the original
    text."""

    kind: str
    text: str
    value: tuple[int, int] | None
    col: int


_WORD_CHARS = frozenset("abcdefghijklmnopqrstuvwxyz'-")


def tokenize(text: str) -> list[Token]:
    """Split ``text`` into tokens; trailing periods and surrounding spaces are dropped."""
    if not isinstance(text, str):
        raise CommandSyntaxError(f"a command must be text, got {type(text).__name__}")
    low = "".join(c.lower() if "A" <= c <= "Z" else c for c in text)
    end = len(low.rstrip())
    while end > 0 and low[end - 1] == ".":
        end = len(low[: end - 1].rstrip())
    tokens: list[Token] = []
    i = 0
    while i < end:
        c = low[i]
        if c.isspace():
            i += 1
        elif "a" <= c <= "z":
            j = i + 1
            while j < end and low[j] in _WORD_CHARS:
                j += 1
            tokens.append(Token("word", low[i:j], None, i + 1))
            i = j
        elif c == ",":
            tokens.append(Token("comma", ",", None, i + 1))
            i += 1
        elif c == "[":
            point, i_next = _read_point(low, i, end)
            tokens.append(Token("point", low[i:i_next], point, i + 1))
            i = i_next
        elif c == "]":
            raise CommandSyntaxError(f"']' at column {i + 1} has no matching '['", i + 1)
        elif c.isdigit() or c == "-":
            raise CommandSyntaxError(
                f"number at column {i + 1} outside a point; write points as [x, y]", i + 1
            )
        elif c == ".":
            raise CommandSyntaxError(f"'.' at column {i + 1}: a command is one sentence", i + 1)
        else:
            raise CommandSyntaxError(f"unexpected character {c!r} at column {i + 1}", i + 1)
    if not tokens:
        raise CommandSyntaxError("empty command: no words at column 1", 1)
    return tokens


def _read_point(s: str, i: int, end: int) -> tuple[tuple[int, int], int]:
    """Read ``[x, y]`` starting at ``s[i] == '['``; return the point and the index after ']'."""
    close = s.find("]", i + 1, end)
    nested = s.find("[", i + 1, end if close < 0 else close)
    if close < 0 or nested >= 0:
        raise CommandSyntaxError(f"unclosed '[' at column {i + 1}", i + 1)
    numbers, col = [], i + 2
    for piece in s[i + 1 : close].split(","):
        lead = len(piece) - len(piece.lstrip())
        item = piece.strip()
        where = col + lead
        if not item:
            raise CommandSyntaxError(f"missing number in the point at column {i + 1}", where)
        body = item[1:] if item[0] == "-" else item
        if not (body.isascii() and body.isdigit()):
            raise CommandSyntaxError(
                f"coordinate {item!r} at column {where} is not an integer", where
            )
        value = int(item)
        if not 0 <= value <= COORD_MAX:
            raise CommandSyntaxError(
                f"coordinate {value} at column {where} is outside 0..{COORD_MAX}", where
            )
        numbers.append(value)
        col += len(piece) + 1
    if len(numbers) != 2:
        raise CommandSyntaxError(
            f"the point at column {i + 1} has {len(numbers)} numbers; a point is [x, y]", i + 1
        )
    return (numbers[0], numbers[1]), close + 1


def format_point(p: tuple[int, int]) -> str:
    """``(x, y)`` -> ``"[x, y]"``."""
    return f"[{p[0]}, {p[1]}]"
