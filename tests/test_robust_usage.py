"""Usage errors of every command: exit 2 with click's message and suggestion, never an internal error (issue 26).

Typer raises the exceptions of its vendored click (``typer._click.exceptions``); the root
group passes them on to Typer's ``main``, which prints ``Usage: ...`` and the error, exit 2.
Every leaf command of the app is enumerated, so a command added later is tested too.
"""

from __future__ import annotations

import pytest
import typer.main
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.cli.common import _debug_first

runner = CliRunner()


def _leaves(command, path=()):
    if hasattr(command, "commands"):
        for name, sub in command.commands.items():
            yield from _leaves(sub, (*path, name))
    else:
        yield path, command


COMMANDS = dict(_leaves(typer.main.get_command(app)))
GROUPS = ["shape", "study"]


def flat(text: str) -> str:
    """Rich's error box taken apart: its borders removed and its wrapped lines joined."""
    return " ".join(text.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


def _usage_error(args: list[str], *fragments: str) -> None:
    result = runner.invoke(app, args)
    output = flat(result.output)
    assert result.exit_code == 2, (args, result.exit_code, output)
    assert "internal error" not in output, output
    assert "Traceback" not in output, output
    for fragment in fragments:
        assert fragment in output, (fragment, output)


def test_every_command_is_enumerated():
    names = {" ".join(p) for p in COMMANDS}
    assert {"run", "check", "view", "report", "sweep", "shape fit", "study convergence"} <= names


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=" ".join)
def test_unknown_option(path):
    _usage_error([*path, "--no-such-option"], "No such option", "--no-such-option")


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=" ".join)
def test_missing_argument(path):
    required = [p for p in COMMANDS[path].params if p.required]
    if not required:
        pytest.skip("no required argument")
    _usage_error(list(path), "Missing", required[0].name)


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["run", "ch4-ex1", "--figures", "bogus"], ("--figures", "'bogus' is not one of")),
        (["shape", "fit", "contour.csv", "--method", "magic"], ("--method", "'magic' is not one of")),
        (["run", "ch4-ex1", "--outptu", "x"], ("--outptu", "--output")),  # click's suggestion
        (["run", "ch4-ex1", "--overwrite=yes"], ("--overwrite",)),
        (["view", "run", "--max-frames", "many"], ("--max-frames", "valid integer")),
        (["bench", "--min-seconds", "soon"], ("--min-seconds", "Invalid value")),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_bad_value(args, fragments):
    _usage_error(args, *fragments)


@pytest.mark.parametrize("name, suggestion", [("runn", "run"), ("chek", "check"), ("reprot", "report")])
def test_misspelled_command_is_suggested(name, suggestion):
    _usage_error([name, "x"], f"No such command '{name}'", f"Did you mean '{suggestion}'")


@pytest.mark.parametrize("group", GROUPS)
def test_misspelled_subcommand(group):
    _usage_error([group, "no-such-thing"], "No such command 'no-such-thing'")


def test_misspelled_subcommand_is_suggested():
    _usage_error(["shape", "fitt", "c.csv"], "Did you mean 'fit'")


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=" ".join)
def test_debug_after_the_command_is_the_root_option(path):
    """``formationkit run --debug x`` means ``formationkit --debug run x``; an unknown option after it is still a usage error."""
    _usage_error([*path, "--debug", "--no-such-option"], "No such option", "--no-such-option")


def test_debug_after_the_command_turns_tracebacks_on(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["check", "--debug", "missing.toml"])
    assert result.exit_code == 2
    assert "Traceback" in result.output and "missing.toml" in result.output


@pytest.mark.parametrize(
    "args, expected",
    [
        (["run", "x"], ["run", "x"]),
        (["--debug", "run", "x"], ["--debug", "run", "x"]),
        (["run", "--debug", "x"], ["--debug", "run", "x"]),
        (["run", "x", "--debug", "--", "--debug"], ["--debug", "run", "x", "--", "--debug"]),
        (["--debug", "run", "--debug"], ["--debug", "run"]),
    ],
)
def test_debug_is_moved_before_the_command(args, expected):
    assert _debug_first(args) == expected
