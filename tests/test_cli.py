"""The front door: every registered subcommand imports and answers --help."""

import subprocess
import sys

import pytest

from hddpg.cli import COMMANDS, main


def test_top_level_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


def test_unknown_command_fails_with_one_line(capsys):
    assert main(["frobnicate"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hddpg: error: unknown command 'frobnicate'\n")  # nothing close


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["evl", "x"], "unknown command 'evl' (did you mean 'eval'?)"),
        (["rnus"], "unknown command 'rnus' (did you mean 'runs'?)"),
        (
            ["protocol", "shwo", "x"],
            "unknown command 'protocol shwo' (did you mean 'protocol show'?)",
        ),
    ],
)
def test_an_unknown_command_names_the_wrong_word_and_the_closest_command(argv, line, capsys):
    assert main(argv) == 2
    assert capsys.readouterr().err.splitlines()[0] == f"hddpg: error: {line}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_answers_help(name):
    r = subprocess.run(
        [sys.executable, "-m", "hddpg.cli", *name.split(), "--help"],
        capture_output=True,
        check=False,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "usage:" in r.stdout
