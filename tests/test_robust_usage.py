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
def test_help_shows_flags_without_a_value(path):
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "<bool>" not in result.output  # a flag takes no value (Typer's default shows one)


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


# ---------------------------------------------------------------------------------------------- a campaign
_WORDS = ["nope", "x.toml", "", "-", "ch4-ex1x", "bad\x1b[31mname", "../..", "/dev/null", "1e309", "-1", "nan", "--"]
_FAST = {  # commands whose every argument below fails fast (no simulation can start: no valid scenario or run)
    "check": ["--json", "--set"],
    "view": ["-o", "--max-frames", "--max-size-mb", "--agents", "--overwrite"],
    "report": ["-o", "--max-frames", "--max-size-mb", "--agents"],
    "compare": ["--json"],
    "animate": ["--frames", "--fps", "--no-mp4", "--overwrite"],
    "delay-margin": ["--band", "--upper", "--iterations", "--plot", "--set", "--workers"],
    "compare-protocols": ["--set", "--workers", "-o"],
}


def _campaign():
    from hypothesis import strategies as st

    word = st.sampled_from(_WORDS) | st.text(max_size=6)

    @st.composite
    def command_line(draw):
        name = draw(st.sampled_from(sorted(_FAST)))
        tokens = draw(st.lists(st.sampled_from(_FAST[name]) | word, max_size=5))
        env = draw(
            st.dictionaries(
                st.sampled_from(["NUMBA_NUM_THREADS", "MPLBACKEND", "FORMATIONKIT_DEBUG"]),
                st.sampled_from(["0", "-3", "x", "agg", "nonsense", "1", ""]),
                max_size=2,
            )
        )
        return [name, *tokens], env

    return command_line()


def test_no_command_line_is_an_internal_error(tmp_path, monkeypatch):
    """Hypothesis over arguments and environment variables: exit 0, 1 or 2, never 3, no traceback."""
    from hypothesis import HealthCheck, given, settings

    monkeypatch.chdir(tmp_path)

    @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
    @given(_campaign())
    def check(case):
        args, env = case
        result = runner.invoke(app, args, env={"FORMATIONKIT_DEBUG": "", **env})
        output = result.output
        assert result.exit_code in (0, 1, 2), (args, env, result.exit_code, output)
        if env.get("FORMATIONKIT_DEBUG", "") in ("", "0"):
            assert "Traceback" not in output, (args, env, output)
        assert "\x1b[31mname" not in output, (args, output)  # the user's ESC is shown escaped, never raw
        assert list(tmp_path.iterdir()) == [], (args, env, sorted(tmp_path.iterdir()))

    check()
