"""Every command's `--help` says what each of its flags does: a flag listed with its default alone, or with half a
sentence, is one a user has to read the source for."""

from __future__ import annotations

import re
from collections.abc import Callable

import pytest

from experiments.cli import main as lab
from experiments.train import main as train
from netem.main import main as netem
from operator_client.main import main as operator
from robot_server.main import main as robot
from router.main import main as router
from shared.data.cli import main as data

LAB = ("demo", "dropout", "collision", "follow", "predictability", "associator", "datastats", "reconstruct", "bench",
       "report", "faults", "soak", "scale", "linkloss")
DATA = ("inspect", "convert", "synth", "split")
COMMANDS: list[tuple[str, Callable[[list[str]], int], list[str]]] = [
    ("plbm-robot", robot, []), ("plbm-operator", operator, []), ("plbm-netem", netem, []),
    ("plbm-router", router, []), ("plbm-train", train, []),
    *[(f"plbm-lab {c}", lab, [c]) for c in LAB], *[(f"plbm-data {c}", data, [c]) for c in DATA]]

METAVAR = r"(?:\{\S*\}\|\S+|\{[^ ]*\}|[A-Z\[][A-Z_ .\[\]]*)"  # FLOAT, {None}|PATH, {a,b}, [STR [STR ...]]
FLAG = re.compile(rf"^(--[a-z][\w.-]*(?:, --[a-z][\w.-]*)?)(?:\s+{METAVAR})?\s*(.*)$")


def descriptions(text: str) -> dict[str, str]:
    """Each flag of a help text (one column of boxes) with its description, the default left out. A flag's wrapped
    lines are indented further than the flag; a group's title and description are not, and end the flag before."""
    entries: list[list[str]] = []
    for raw in text.splitlines():
        body = raw.rstrip().removesuffix("│")[1:]  # the box's left edge: drawn, or a space off a terminal
        line, indent = body.strip(), len(body) - len(body.lstrip(" "))
        m = FLAG.match(line) if indent <= 2 else None
        if m:
            entries.append([m.group(1), m.group(2)])
        elif entries and line and indent > 2:
            entries[-1][1] += " " + line
    return {flag: " ".join(re.sub(r"\(default:[^)]*\)", "", words).split()) for flag, words in entries}


def undescribed(text: str) -> list[str]:
    """The flags of a help text whose entry has nothing but a metavar and a default."""
    return [flag for flag, words in descriptions(text).items() if not words]


# a description that ends on one of these, or with its parentheses open, was cut off: the help shows a field's
# comment up to the end of its first line only, so that line must say it all (the lines below it are for the code)
DANGLING = {"a", "an", "and", "are", "as", "at", "but", "by", "for", "from", "if", "is", "its", "of", "or", "than",
            "that", "the", "their", "to", "when", "where", "which", "whose", "with"}


def cut_off(text: str) -> list[str]:
    """The flags of a help text whose description stops mid-sentence."""
    out = []
    for flag, words in descriptions(text).items():
        last = words.rstrip(".").rsplit(" ", 1)[-1].lower()
        if last in DANGLING or words.endswith((":", ",", ";", "(")) or words.count("(") > words.count(")"):
            out.append(flag)
    return out


def test_undescribed_finds_a_bare_flag() -> None:
    text = ("│ --seed INT             the scenario's seed (default: 0)     │\n"
            "│ --duration-s {None}|FLOAT                                   │\n"
            "│                        (default: None)                      │\n"
            "│ --json, --no-json      print JSON (default: False)          │\n"
            "│ --session STR                                               │\n"
            "│       Zenoh session name, as --seed and (default: default)  │\n"
            "│       --json say (default: default)                         │\n")
    assert undescribed(text) == ["--duration-s"]


def test_a_group_heading_does_not_describe_the_flag_before_it() -> None:
    boxed = ("│ --seed INT                                                  │\n"
             "╰─────────────────────────────────────────────────────────────╯\n"
             "╭─ brain options ─────────────────────────────────────────────╮\n"
             "│ Watchdog times and what the brain may do.                   │\n")
    plain = ("  --seed INT                                                    \n"
             "                                                                \n"
             " brain options                                                  \n"
             " -------------------------------------------------------------- \n"
             "  Watchdog times and what the brain may do.                     \n")
    assert undescribed(boxed) == undescribed(plain) == ["--seed"]


def test_cut_off_finds_a_description_that_stops_mid_sentence() -> None:
    text = ("│ --decoder.mode {style,anchored}                             │\n"
            "│       anchored: every received pose re-anchors the decoder, │\n"
            "│       which (default: anchored)                             │\n"
            "│ --jitter-ms FLOAT  uniform jitter, +- this (default: 0.0)   │\n"
            "│ --gap INT   the errors at each length (up to (default: 4)   │\n")
    assert cut_off(text) == ["--decoder.mode", "--gap"]


@pytest.mark.parametrize(("name", "entry", "argv"), COMMANDS, ids=[c[0] for c in COMMANDS])
def test_every_flag_is_described(name: str, entry: Callable[[list[str]], int], argv: list[str],
                                 capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "80")  # one column of boxes
    with pytest.raises(SystemExit) as done:
        entry([*argv, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert "--" in text, f"{name} --help printed no flags"
    assert undescribed(text) == [], f"{name} --help lists flags with no description"
    assert cut_off(text) == [], f"{name} --help cuts these flags' descriptions off mid-sentence"
