"""The thesis's checkable claims: the data file ``claims.toml`` beside this module, validated.

Each ``[[claims]]`` entry names one statement of the thesis (its line in the thesis's text, the words
it quotes, the value as printed), the built-in scenario that reproduces it, the metric that measures
it (a path into the run's ``metrics.json``, or into its ``plan.json`` / study row with a ``plan.`` /
``row.`` prefix) and how the two are compared; each ``[[figures]]`` entry names a numbered figure of
the thesis and the file of the run that draws its analogue.  The claims are data, not code: a metric
that is renamed is a one-line change of the file, and a claim whose metric is missing is reported as
not checkable, naming it (:mod:`formationkit.studies.verdicts`).

The file is read with :mod:`importlib.resources`, so it must ship with the package
(``[tool.setuptools.package-data]`` lists ``studies/claims.toml``).
"""

from __future__ import annotations

import re
import tomllib
from enum import Enum
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import FormationError

__all__ = [
    "Check",
    "Claim",
    "ClaimsFile",
    "FigureRef",
    "CLAIMS_FILE",
    "load_claims",
    "parse_claims",
    "quote_mismatches",
    "normalise",
]

CLAIMS_FILE = "claims.toml"
"""The data file's name inside :mod:`formationkit.studies`."""

Chapter = Literal["ch2", "ch3", "ch4"]


class Check(str, Enum):
    """How a claim's measured value is compared with the thesis's.

    ``close``: ``|measured - value| <= tolerance + rel_tolerance |value|``; ``at_most`` / ``at_least``:
    ``measured <= value`` / ``>= value``; ``between``: ``value[0] <= measured <= value[1]``; ``equals``:
    the same value (lists compared as sets of ids when ``unordered``); ``none``: nothing a simulation
    can measure (``why`` says what is missing).
    """

    CLOSE = "close"
    AT_MOST = "at_most"
    AT_LEAST = "at_least"
    BETWEEN = "between"
    EQUALS = "equals"
    NONE = "none"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class FigureRef(_Strict):
    """A numbered figure of the thesis and the figure of a run that draws its analogue.

    Attributes
    ----------
    number : str
        The thesis's number, ``"2.12"`` (``"2.14a"`` for a panel).
    line : int
        The line of the thesis's text holding its caption (``Figure 2.12: ...``).
    scenario : str
        The built-in whose run draws it.
    file : str
        The PNG written by :func:`formationkit.viz.figures.plot_run` (``figures/<file>``).
    caption : str
        What the thesis's figure shows (short).
    """

    number: Annotated[str, Field(pattern=r"^[2-4]\.\d+[a-z]?$")]
    line: Annotated[int, Field(ge=1)]
    scenario: Annotated[str, Field(min_length=1)]
    file: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]+\.png$")]
    caption: str = ""

    @property
    def label(self) -> str:
        """``Fig. 2.12``."""
        return f"Fig. {self.number}"


class Claim(_Strict):
    """One checkable (or explicitly uncheckable) claim of the thesis.

    Attributes
    ----------
    id : str
        Unique, lower-case words joined by dashes.
    chapter : {"ch2", "ch3", "ch4"}
    line : int
        The line of the thesis's text (1-based) that states it.
    quote : str
        Words of that line, verbatim (whitespace collapsed): the test checks that the line holds them.
    thesis : str
        The thesis's number or statement as the report shows it (``"0.32 / 0.55 / 1.23 m"``).
    where : str
        Table, figure or example (``"Table 2.2"``), for the report.
    scenario : str or None
        The built-in that reproduces it; None only with ``check = "none"``.
    metric : str or None
        A path into ``metrics.json`` (``summary.state_error_final_max``,
        ``followers[*].tvf.ex_overshoot``, ``network.no_spanning_tree_intervals[0].cut_off``), or
        into ``plan.json`` (``plan.diagnostics.leader_input_bound``) or the study row (``row.lambda0``).
    versus : str or None
        Another built-in: the measured value is then ``metric(scenario) / metric(versus)`` (elementwise).
    check : Check
    value : float, bool, str or list, optional
        The comparison's reference (a list compares elementwise, or is ``[lo, hi]`` for ``between``).
    tolerance, rel_tolerance : float
        Of ``close`` (absolute [the metric's unit] and relative).
    unordered : bool
        ``equals`` on lists compares them as sets.
    erratum : str
        The correction of the README's "Corrections to the printed thesis" it depends on (``"ch2 E11"``).
    figure : str or None
        A figure number of ``[[figures]]`` shown beside the claim.
    why : str
        Why a ``check = "none"`` claim cannot be measured.
    note : str
        What the report should say next to the verdict (a known cause of a deviation).
    """

    id: Annotated[str, Field(pattern=r"^[a-z0-9]+(-[a-z0-9.]+)*$")]
    chapter: Chapter
    line: Annotated[int, Field(ge=1)]
    quote: Annotated[str, Field(min_length=8)]
    thesis: Annotated[str, Field(min_length=1)]
    where: str = ""
    scenario: str | None = None
    metric: str | None = None
    versus: str | None = None
    check: Check
    value: float | bool | str | list[float | int | str] | None = None
    tolerance: Annotated[float, Field(ge=0)] = 0.0
    rel_tolerance: Annotated[float, Field(ge=0)] = 0.0
    unordered: bool = False
    erratum: str = ""
    figure: str | None = None
    why: str = ""
    note: str = ""

    @model_validator(mode="after")
    def _consistent(self):
        if self.check is Check.NONE:
            if not self.why:
                raise ValueError('check = "none" needs why = "..." (what a simulation cannot measure)')
            return self
        if self.scenario is None or self.metric is None:
            raise ValueError(f'check = "{self.check.value}" needs scenario and metric')
        if self.value is None:
            raise ValueError(f'check = "{self.check.value}" needs value')
        if self.check is Check.BETWEEN and not (isinstance(self.value, list) and len(self.value) == 2):
            raise ValueError('check = "between" needs value = [lo, hi]')
        if self.check in (Check.CLOSE, Check.AT_MOST, Check.AT_LEAST):
            values = self.value if isinstance(self.value, list) else [self.value]
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
                raise ValueError(f'check = "{self.check.value}" needs a number (or a list of numbers) as value')
        if self.check is Check.CLOSE and self.tolerance == 0 and self.rel_tolerance == 0:
            raise ValueError('check = "close" needs tolerance or rel_tolerance > 0')
        return self

    @property
    def scenarios(self) -> tuple[str, ...]:
        """The built-ins this claim needs (none for ``check = "none"``)."""
        return tuple(s for s in (self.scenario, self.versus) if s is not None)


class ClaimsFile(_Strict):
    """The whole data file: ``[[claims]]`` and ``[[figures]]``."""

    claims: list[Claim]
    figures: list[FigureRef] = []

    @model_validator(mode="after")
    def _unique(self):
        ids = [c.id for c in self.claims]
        twice = sorted({i for i in ids if ids.count(i) > 1})
        if twice:
            raise ValueError(f"claim ids must be unique: {twice} appear more than once")
        numbers = [f.number for f in self.figures]
        twice = sorted({n for n in numbers if numbers.count(n) > 1})
        if twice:
            raise ValueError(f"figure numbers must be unique: {twice} appear more than once")
        unknown = [f"{c.id} (figure {c.figure!r})" for c in self.claims if c.figure not in (None, *numbers)]
        if unknown:
            raise ValueError(f"claims name figures that [[figures]] does not list: {', '.join(unknown)}")
        return self

    def figure(self, number: str | None) -> FigureRef | None:
        """The figure of ``number``, or None."""
        return next((f for f in self.figures if f.number == number), None)

    def scenarios(self) -> list[str]:
        """Every built-in the claims and figures need, in file order."""
        names: dict[str, None] = {}
        for c in self.claims:
            names.update(dict.fromkeys(c.scenarios))
        names.update(dict.fromkeys(f.scenario for f in self.figures))
        return list(names)


def _format(source: str, err: ValidationError, data: dict) -> str:
    lines = []
    for e in err.errors():
        loc = list(e["loc"])
        where = ".".join(str(p) for p in loc)
        if len(loc) >= 2 and loc[0] in ("claims", "figures") and isinstance(loc[1], int):
            entries = data.get(loc[0]) or []
            entry = entries[loc[1]] if loc[1] < len(entries) and isinstance(entries[loc[1]], dict) else {}
            name = entry.get("id") or entry.get("number")
            if name is not None:
                where = f"{loc[0]}[{name!r}]" + "".join(f".{p}" for p in loc[2:])
        message = e["msg"].removeprefix("Value error, ")
        lines.append(f"  {where}: {message}" if where else f"  {message}")
    return f"{source}: invalid claims file\n" + "\n".join(lines)


def parse_claims(data: dict, *, source: str) -> ClaimsFile:
    """Validate a parsed claims document; errors name the file, the claim and the key.

    Raises
    ------
    FormationError
        If the document does not match the schema.
    """
    try:
        return ClaimsFile.model_validate(data)
    except ValidationError as err:
        raise FormationError(_format(source, err, data)) from None


def load_claims(path: str | Path | None = None) -> ClaimsFile:
    """The claims file shipped with formationkit (or ``path``), validated.

    Parameters
    ----------
    path : str or Path, optional
        Another claims file (the same schema); the packaged ``claims.toml`` when None.

    Raises
    ------
    FormationError
        If the file is missing, is not TOML or does not match the schema.
    """
    if path is None:
        source = f"formationkit/studies/{CLAIMS_FILE}"
        try:
            text = resources.files(__package__).joinpath(CLAIMS_FILE).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise FormationError(
                f"{source} is not installed with formationkit: pyproject.toml's [tool.setuptools.package-data] "
                "must list studies/claims.toml"
            ) from None
    else:
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise FormationError(f"{path}: cannot read the claims file ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FormationError(f"{source}: not valid TOML: {exc}") from None
    return parse_claims(data, source=source)


def normalise(text: str) -> str:
    """``text`` with runs of white space as one space, stripped (how quotes are compared with the thesis)."""
    return re.sub(r"\s+", " ", text).strip()


def quote_mismatches(claims: ClaimsFile, thesis_lines: list[str]) -> list[str]:
    """Every claim or figure whose cited line does not exist or does not hold its quote (one message each).

    Parameters
    ----------
    claims : ClaimsFile
    thesis_lines : list of str
        The thesis's text, one entry per line (line ``k`` is ``thesis_lines[k - 1]``).

    Returns
    -------
    list of str
        Empty when every citation holds.
    """
    out = []
    cited = [(c.id, c.line, c.quote) for c in claims.claims]
    cited += [(f.label, f.line, f"Figure {f.number.rstrip('abcdefgh')}:") for f in claims.figures]
    for name, line, quote in cited:
        if not 1 <= line <= len(thesis_lines):
            out.append(f"{name}: line {line} does not exist (the thesis has {len(thesis_lines)} lines)")
        elif normalise(quote) not in normalise(thesis_lines[line - 1]):
            out.append(f"{name}: line {line} does not contain {quote!r}")
    return out
