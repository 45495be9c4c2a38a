"""Every command answers ``--help``; the commands docs/guide names are the commands the parser
has, both ways; the command table of docs/guide/install.md carries each command's ``--help``
line word for word."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

import gyroservice
from gyroservice.cli.main import build_parser

GUIDE = Path(gyroservice.__file__).resolve().parent.parent / "docs" / "guide"
#: code spans that start with "gyroservice WORD" but name no command
NOT_COMMANDS = {"north"}  # `gyroservice north finder`: the model id in 126996 (nmea2000.md)
_CODE_SPAN = re.compile(r"`([^`\n]+)`")
_COMMAND = re.compile(r"^(?:\$ |sudo )?(?:\S*/)?gyroservice ([a-z][a-z0-9-]*)(?=\s|$)")
_TABLE_ROW = re.compile(r"^\| `gyroservice ([a-z][a-z0-9-]*)` \| (.+) \|$")


def subcommands() -> dict[str, str]:
    """The parser's commands and their one-line help."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {a.dest: a.help or "" for a in sub._choices_actions}


def code_chunks(text: str) -> list[str]:
    """Inline code spans, and the lines of fenced or indented code blocks."""
    chunks, fenced = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif fenced or line.startswith("    "):
            chunks.append(line.strip())
        else:
            chunks += _CODE_SPAN.findall(line)
    return chunks


def documented_commands() -> dict[str, set[str]]:
    """Each command a code span or code line of docs/guide starts with, and the pages."""
    found: dict[str, set[str]] = {}
    for page in sorted(GUIDE.glob("*.md")):
        for chunk in code_chunks(page.read_text()):
            m = _COMMAND.match(chunk)
            if m and m.group(1) not in NOT_COMMANDS:
                found.setdefault(m.group(1), set()).add(page.name)
    return found


@pytest.mark.parametrize("command", sorted(subcommands()))
def test_every_command_answers_help(command, capsys):
    with pytest.raises(SystemExit) as ei:
        build_parser().parse_args([command, "--help"])
    assert ei.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: gyroservice {command} ")


def test_the_code_reader_finds_commands_and_skips_prose():
    text = (
        "run it:\n\n    sudo /opt/x/bin/gyroservice frob --y\n\nsee `gyroservice zap` and gyroservice quux\n"
    )
    assert [m.group(1) for c in code_chunks(text) if (m := _COMMAND.match(c))] == ["frob", "zap"]


@pytest.mark.checkout(reason="reads docs/guide of the source tree")
def test_commands_in_the_guide_exist_and_every_command_is_in_the_guide():
    documented, have = documented_commands(), subcommands()
    assert {c: pages for c, pages in documented.items() if c not in have} == {}
    assert sorted(set(have) - set(documented)) == []


@pytest.mark.checkout(reason="reads docs/guide/install.md of the source tree")
def test_install_guide_lists_every_command_with_its_help_line():
    rows = dict(
        m.groups()
        for line in (GUIDE / "install.md").read_text().splitlines()
        if (m := _TABLE_ROW.match(line))
    )
    assert rows == subcommands()
