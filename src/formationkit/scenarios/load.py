"""Reading scenario files: built-in names or paths, with errors that name the key."""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import tomli_w
from pydantic import ValidationError

from ..errors import ScenarioError
from .overrides import apply_overrides
from .schema import Scenario

__all__ = ["load_scenario", "builtin_names", "list_scenarios", "scenario_to_toml"]

_BUILTIN = "formationkit.scenarios.builtin"


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with formationkit, sorted."""
    return sorted(p.name[:-5] for p in resources.files(_BUILTIN).iterdir() if p.name.endswith(".toml"))


def list_scenarios() -> list[tuple[str, str]]:
    """``(name, first line of description)`` of every built-in scenario."""
    out = []
    for name in builtin_names():
        sc = load_scenario(name)
        out.append((name, sc.description.strip().splitlines()[0] if sc.description.strip() else ""))
    return out


def _format_validation(source: str, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in e["loc"]).replace(".[", "[")
        value = e.get("input")
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check its spelling; see the built-in scenarios for the known keys)"
        elif e["type"] == "missing":
            shown = "(missing)"
            msg = "required key is missing"
        if not loc:                     # a rule over several tables: the whole document is no help
            msg = msg.removeprefix("Value error, ")
            lines.append(f"  {msg}")
            continue
        lines.append(f"  {loc} = {shown}: {msg}")
    return f"{source}: invalid scenario\n" + "\n".join(lines)


def parse_scenario(data: dict, *, source: str) -> Scenario:
    """Validate a parsed TOML document."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_validation(source, err)) from None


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
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError(f"{path}: no such scenario file (built-in names: {', '.join(builtin_names())})")
        source, raw = str(path), path.read_bytes()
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
