"""Reading scenario files: built-in names or paths, with errors that name the key."""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import tomli_w
from pydantic import ValidationError

from ..errors import ScenarioError
from .overrides import apply_overrides
from .schema import Scenario, known_keys

__all__ = ["load_scenario", "builtin_names", "list_scenarios", "scenario_to_toml"]

_BUILTIN = "formationkit.scenarios.builtin"


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with formationkit, sorted."""
    return sorted(p.name[:-5] for p in resources.files(_BUILTIN).iterdir() if p.name.endswith(".toml"))


def list_scenarios() -> list[tuple[str, str]]:
    """``(name, first sentence of description)`` of every built-in scenario (a sentence wrapped over
    lines is joined, never cut mid-sentence)."""
    out = []
    for name in builtin_names():
        sc = load_scenario(name)
        out.append((name, first_sentence(sc.description)))
    return out


def first_sentence(text: str) -> str:
    """The first sentence of ``text``'s first paragraph, its wrapped lines joined (``e.g.`` does not end it)."""
    paragraph = " ".join(text.strip().split("\n\n")[0].split())
    end = re.search(r"(?<!e\.g)(?<!i\.e)(?<![A-Z])[.!?](?=\s+[A-Z(])", paragraph)
    return paragraph[: end.end()] if end else paragraph


#: Location parts pydantic adds for the members of a union (``leader.x0[1].float``): not scenario keys.
_UNION_MEMBER = re.compile(
    r"(float|int|str|bool|uav-ugv|space-curve|(list|dict|union|literal|nullable|tagged-union|"
    r"function-[a-z]+|constrained-[a-z]+|json-or-python)\[.*\]|function-[a-z]+)"
)


def _format_validation(source: str, err: ValidationError) -> str:
    lines: dict[str, list[str]] = {}
    shown_at: dict[str, str] = {}
    for e in err.errors():
        parts = [p for p in e["loc"] if isinstance(p, int) or not _UNION_MEMBER.fullmatch(str(p))]
        loc = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in parts).replace(".[", "[")
        value = e.get("input")
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check its spelling; see the built-in scenarios for the known keys)"
            key = str(parts[-1]) if parts else ""
            near = difflib.get_close_matches(key, sorted(known_keys() - {key}), n=1, cutoff=0.7)
            if near:
                msg = f"unknown key; did you mean {near[0]!r}? (see the built-in scenarios for the known keys)"
        elif e["type"] == "missing":
            shown = "(missing)"
            msg = "required key is missing"
        elif isinstance(value, float) and not math.isfinite(value):
            msg = "not finite: expected a finite number (NaN and infinities are refused)"
        msg = msg.removeprefix("Value error, ")
        shown_at.setdefault(loc, shown)
        if msg not in lines.setdefault(loc, []):
            lines[loc].append(msg)
    out = []
    for loc, msgs in lines.items():
        if any(m.startswith("not finite") for m in msgs):
            msgs = [m for m in msgs if m.startswith("not finite")]
        if not loc:  # a rule over several tables: the whole document is no help
            out.extend(f"  {m}" for m in msgs)
            continue
        out.append(f"  {loc} = {shown_at[loc]}: {'; or '.join(msgs)}")
    return f"{source}: invalid scenario\n" + "\n".join(out)


def parse_scenario(data: dict, *, source: str) -> Scenario:
    """Validate a parsed TOML document."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_validation(source, err)) from None
    except RecursionError:
        raise ScenarioError(f"{source}: arrays or tables nested too deeply for a scenario") from None


def load_scenario(path_or_name: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a scenario from a TOML file or by built-in name (``formationkit list``).

    Parameters
    ----------
    path_or_name
        A ``.toml`` file or the name of a built-in scenario.
    overrides
        ``KEY=VALUE`` strings (``--set`` on the command line), applied in order to
        the parsed file before validation, e.g. ``["simulation.t_end=40"]``; see
        :func:`formationkit.scenarios.overrides.parse_override` for the syntax.

    Raises
    ------
    ScenarioError
        If the file is missing, is not TOML, an override is malformed, or the
        result does not match the schema; the message names the file (and the
        overrides), the key, the value and what was expected.
    """
    text_name = str(path_or_name)
    path = Path(path_or_name)
    # a directory named like a built-in (``run demo -o demo``, then again) does not hide the built-in
    shadowed = path.is_dir() and path.suffix != ".toml" and text_name in builtin_names()
    if path.suffix == ".toml" or (path.exists() and not shadowed):
        if path.is_dir():
            raise ScenarioError(f"{path} is a directory; expected a scenario .toml file or a built-in name")
        if path.exists() and not path.is_file():
            raise ScenarioError(f"{path} is not a regular file (a device or pipe); expected a scenario .toml file")
        if not path.exists():
            raise ScenarioError(f"{path}: no such scenario file (built-in names: {', '.join(builtin_names())})")
        try:
            source, raw = str(path), path.read_bytes()
        except OSError as exc:
            raise ScenarioError(
                f"{path}: cannot read the scenario file ({(exc.strerror or str(exc)).lower()})"
            ) from None
        if not raw.strip():
            raise ScenarioError(f"{path} is empty; expected a scenario (see 'formationkit list' for examples)")
    elif text_name in builtin_names():
        source = f"built-in scenario {text_name!r}"
        raw = resources.files(_BUILTIN).joinpath(f"{text_name}.toml").read_bytes()
    else:
        raise ScenarioError(
            f"{text_name!r} is neither a scenario file nor a built-in scenario; built-in names: "
            f"{', '.join(builtin_names())}"
        )
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: arrays or tables nested too deeply for a scenario") from None
    if overrides:
        try:
            data = apply_overrides(data, overrides)
        except ScenarioError as exc:
            raise ScenarioError(f"{source}: {exc}") from None
        source += " with " + " ".join(f"--set {text}" for text in overrides)
    return parse_scenario(data, source=source)


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario with every default filled in, as TOML (``scenario.resolved.toml``)."""
    return tomli_w.dumps(scenario.model_dump(mode="json", exclude_none=True))
