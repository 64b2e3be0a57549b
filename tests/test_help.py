"""Every command's `--help` says what each of its flags does: a flag listed with its default alone is one a user
has to read the source for."""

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
       "report", "faults", "soak", "scale")
DATA = ("inspect", "convert", "synth", "split")
COMMANDS: list[tuple[str, Callable[[list[str]], int], list[str]]] = [
    ("plbm-robot", robot, []), ("plbm-operator", operator, []), ("plbm-netem", netem, []),
    ("plbm-router", router, []), ("plbm-train", train, []),
    *[(f"plbm-lab {c}", lab, [c]) for c in LAB], *[(f"plbm-data {c}", data, [c]) for c in DATA]]

METAVAR = r"(?:\{\S*\}\|\S+|\{[^ ]*\}|[A-Z\[][A-Z_ .\[\]]*)"  # FLOAT, {None}|PATH, {a,b}, [STR [STR ...]]
FLAG = re.compile(rf"^(--[a-z][\w.-]*(?:, --[a-z][\w.-]*)?)(?:\s+{METAVAR})?\s*(.*)$")


def undescribed(text: str) -> list[str]:
    """The flags of a help text (one column of boxes) whose entry has nothing but a metavar and a default."""
    entries: list[list[str]] = []
    for raw in text.splitlines():
        body = raw.rstrip().removesuffix("│")[1:]  # the box's left edge: drawn, or a space off a terminal
        line = body.strip()
        m = FLAG.match(line) if len(body) - len(body.lstrip(" ")) <= 2 else None  # a wrapped line is indented further
        if m:
            entries.append([m.group(1), m.group(2)])
        elif entries and line and not line.startswith(("╭", "╰", "─", "---")):
            entries[-1][1] += " " + line
    return [flag for flag, words in entries if not re.sub(r"\(default:[^)]*\)", "", words).strip()]


def test_undescribed_finds_a_bare_flag() -> None:
    text = ("│ --seed INT             the scenario's seed (default: 0)     │\n"
            "│ --duration-s {None}|FLOAT                                   │\n"
            "│                        (default: None)                      │\n"
            "│ --json, --no-json      print JSON (default: False)          │\n"
            "│ --session STR                                               │\n"
            "│       Zenoh session name, as --seed and (default: default)  │\n"
            "│       --json say (default: default)                         │\n")
    assert undescribed(text) == ["--duration-s"]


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
