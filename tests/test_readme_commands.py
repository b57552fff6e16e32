"""Every command of README.md works as written, on a fresh copy of the repository (issue 13).

The fenced ``sh`` blocks of README.md are parsed; every line that starts with
``formationkit`` is run, in README order, with the virtual environment's console
script, in a temporary copy of the files git knows (tracked, and untracked but not
ignored: the tree as it will be committed), so a command that needs a file the
repository does not ship, or the output of a command that comes later, fails here.

The runs are shortened only the way README.md itself says ("To try the commands
quickly, ..."): :data:`QUICK` holds those options per command, and the first test
checks that README.md states each of them verbatim.  Commands are grouped into chains
that depend on each other's outputs (a run, then its animation and comparisons); the
chains run two at a time.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import HANG_WATCHDOG_S

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
CONSOLE_SCRIPT = Path(sys.executable).with_name("formationkit")

#: The shortening README.md documents, per command (appended; the last value of an option wins).
QUICK = {
    "run": ["--set", "simulation.t_end=2"],
    "check": ["--set", "simulation.t_end=2"],
    "reproduce": ["--set", "simulation.t_end=2"],
    "compare-protocols": ["--set", "simulation.t_end=2"],
    "delay-margin": ["--set", "simulation.t_end=2", "--band", "10"],
    "animate": ["--frames", "10"],
    "bench": ["--sizes", "10", "--unicycle-sizes", "10", "--space-sizes", "10", "--min-seconds", "0.05"],
}


def readme_commands() -> list[list[str]]:
    """The ``formationkit`` lines of the fenced shell blocks, split as a shell would (comments dropped)."""
    commands = []
    for block in re.findall(r"^```(?:sh|bash|shell|console)\n(.*?)^```", README, re.DOTALL | re.MULTILINE):
        for line in block.splitlines():
            line = line.strip().removeprefix("$ ")
            if line.startswith("formationkit"):
                commands.append(shlex.split(line, comments=True))
    return commands


COMMANDS = readme_commands()


def _option_text(args: list[str]) -> str:
    return " ".join(args)


def test_readme_states_the_shortening_it_allows():
    text = " ".join(README.split())
    for name, extra in QUICK.items():
        shown = _option_text(extra) if name != "delay-margin" else "--band 10"
        assert f"`{shown}`" in text or shown in text, f"README.md does not say {shown!r} for {name}"
        assert f"`{name}`" in text


def test_readme_has_the_commands_of_every_family():
    used = {c[1] for c in COMMANDS}
    assert {"list", "check", "run", "animate", "compare", "compare-protocols", "delay-margin", "shape", "bench"} <= used
    assert len(COMMANDS) >= 20


def test_readme_scenario_example_is_the_shipped_file():
    """``formationkit run examples/mine.toml`` runs the scenario that "Writing a scenario" shows."""
    (block,) = [b for b in re.findall(r"^```toml\n(.*?)^```", README, re.DOTALL | re.MULTILINE) if 'name = "mine"' in b]
    assert tomllib.loads(block) == tomllib.loads((ROOT / "examples" / "mine.toml").read_text())


def _fresh_copy(dest: Path) -> Path:
    listed = (
        subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            capture_output=True,
            check=True,
        )
        .stdout.decode()
        .split("\0")
    )
    for name in filter(None, listed):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def _outputs(args: list[str]) -> set[str]:
    """Paths a command writes (``-o``/``--output``/``--plot`` values), and the run directory ``animate`` adds to."""
    out = {args[k + 1] for k, a in enumerate(args[:-1]) if a in ("-o", "--output", "--plot")}
    if args[1] == "animate":
        out.add(args[2])
    return out


def _inputs(args: list[str]) -> set[str]:
    """Paths a command reads that an earlier command may write (positional arguments that look like paths)."""
    return {a for a in args[2:] if "/" in a or a.endswith(".json")} - _outputs(args)


def _chains(commands: list[list[str]]) -> list[list[list[str]]]:
    """Commands grouped so that each one runs after the commands that write what it reads (README order kept)."""
    chains: list[list[list[str]]] = []
    owner: dict[str, int] = {}
    for args in commands:
        parents = {owner[p] for p in _inputs(args) if p in owner}
        parents |= {owner[p] for p in _outputs(args) if p in owner}
        if parents:
            k = min(parents)
            for other in sorted(parents - {k}, reverse=True):  # merge chains this command joins
                chains[k] += chains[other]
                chains[other] = []
                owner.update({p: k for p, o in owner.items() if o == other})
        else:
            chains.append([])
            k = len(chains) - 1
        chains[k].append(args)
        owner.update(dict.fromkeys(_outputs(args), k))
    return [c for c in chains if c]


def _run_chain(chain: list[list[str]], cwd: Path) -> list[tuple[list[str], subprocess.CompletedProcess]]:
    done = []
    for args in chain:
        command = [str(CONSOLE_SCRIPT), *args[1:], *QUICK.get(args[1], [])]
        result = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=HANG_WATCHDOG_S)
        done.append((args, result))
        if result.returncode != 0:
            break
    return done


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git to list the repository's files")
def test_every_readme_command_works_on_a_fresh_copy(tmp_path):
    assert CONSOLE_SCRIPT.is_file(), CONSOLE_SCRIPT
    copy = _fresh_copy(tmp_path / "repo")
    assert not (copy / "out").exists()
    chains = _chains(COMMANDS)
    assert sum(len(c) for c in chains) == len(COMMANDS)
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = [r for chain in pool.map(lambda c: _run_chain(c, copy), chains) for r in chain]
    failures = [
        f"$ {shlex.join(args)}\n(exit {r.returncode})\n{r.stderr[-2000:]}" for args, r in results if r.returncode != 0
    ]
    assert not failures, "\n\n".join(failures)
    assert len(results) == len(COMMANDS)
    for args, r in results:
        assert "Traceback" not in r.stderr, shlex.join(args)
    # what the README says the commands write is there
    assert (copy / "out" / "ex1" / "metrics.json").is_file()
    assert (copy / "out" / "ex1" / "animation.gif").is_file() and (copy / "out" / "ex1" / "animation.mp4").is_file()
    assert (copy / "shape.json").is_file() and (copy / "shape.png").is_file() and (copy / "out" / "dm.png").is_file()
    assert not list(copy.rglob(".*.tmp*"))
