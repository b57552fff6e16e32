"""Two saved runs side by side: per-follower and summary metrics with their ratios.

The analogue of the thesis's Table 2.2 (case 1 against case 2) for any two run
directories written by ``formationkit run SCENARIO -o DIR``.  Pure logic on the
``metrics.json`` dictionaries; printing lives in :mod:`formationkit.cli.compare`.

Every follower's numeric fields are flattened to dotted names (``tvf.mean_abs_ex``,
``deployment.ipf_log_slope`` for chapter-2 missions; ``distance_to_curve_final`` ... for chapter 3;
``output_error_rms``, ``settling_time`` ... for chapter-4 runs), and so are the top-level ``summary``
numbers.  Metrics both runs have are compared for followers matched by ``id``.

``ratio`` is the ratio of magnitudes ``|B| / |A|`` (run B over run A): the
"implied ratios" of Table 2.2, where the signed overshoots may be negative.  It is
None when ``A`` is 0 or either value is null (or not finite).  ``diff`` is the
signed ``B - A``, None when either value is null.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..enums import MissionKind
from ..errors import FormationError
from ..io.run_directory import RunDirectory

__all__ = ["FAMILIES", "RATIO", "load_run_metrics", "run_family", "flatten_numbers", "compare_values", "compare_runs"]

#: Run families (the runs' missions) and how they are named in messages.
FAMILIES = {
    MissionKind.TVF.value: "a chapter-4 run",
    MissionKind.UAV_UGV.value: "a chapter-2 mission run",
    MissionKind.SPACE_CURVE.value: "a chapter-3 deployment run",
}
#: What ``ratio`` means, for headers and the JSON output.
RATIO = "|B| / |A|"


def run_family(metrics: dict) -> str | None:
    """The run's mission (:class:`~formationkit.enums.MissionKind` value), or None if it is of no known family.

    ``metrics.json`` names it (``"mission"``); for runs written before it did, it is told from the metrics:
    ``tvf``/``deployment`` per follower for chapter 2, ``output_error_final`` for chapter 4.
    """
    if "mission" in metrics:
        mission = metrics["mission"]
        return mission if mission in FAMILIES else None
    followers = metrics.get("followers") or []
    summary = metrics.get("summary") or {}
    if "switch_time" in summary or any(isinstance(f, dict) and ("tvf" in f or "deployment" in f) for f in followers):
        return MissionKind.UAV_UGV.value
    if "output_error_final_max" in summary or any(isinstance(f, dict) and "output_error_final" in f for f in followers):
        return MissionKind.TVF.value
    return None


def load_run_metrics(run_dir: str | Path) -> dict:
    """The ``metrics.json`` of a run directory, checked for the layout ``formationkit run`` writes.

    Raises
    ------
    FormationError
        The directory is missing (or not a directory), ``metrics.json`` is missing or not
        valid JSON, or it lacks ``summary``/``followers`` (a follower without an integer
        ``id``) or is of no known family.  The message names the path.
    """
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise FormationError(f"{run_dir}: no such run directory (write one with 'formationkit run SCENARIO -o DIR')")
    if not run_dir.is_dir():
        raise FormationError(f"{run_dir}: not a directory; expected a run directory written by 'formationkit run'")
    path = RunDirectory(run_dir).metrics
    if not path.is_file():
        raise FormationError(
            f"{path}: missing; {run_dir} is not a run directory written by 'formationkit run' "
            "(or the run did not finish writing)"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise FormationError(f"{path}: cannot be read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise FormationError(f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    if not isinstance(data, dict):
        raise FormationError(
            f"{path}: expected a JSON object with 'summary' and 'followers', got {type(data).__name__}"
        )
    if not isinstance(data.get("summary"), dict):
        raise FormationError(f"{path}: invalid metrics: 'summary' is missing or not an object")
    followers = data.get("followers")
    if not isinstance(followers, list):
        raise FormationError(f"{path}: invalid metrics: 'followers' is missing or not a list")
    seen = set()
    for k, f in enumerate(followers):
        fid = f.get("id") if isinstance(f, dict) else None
        if not isinstance(fid, int) or isinstance(fid, bool):
            raise FormationError(f"{path}: invalid metrics: followers[{k}] has no integer 'id'")
        if fid in seen:
            raise FormationError(f"{path}: invalid metrics: follower id {fid} appears twice")
        seen.add(fid)
    if run_family(data) is None:
        raise FormationError(
            f"{path}: not the metrics of a known mission ('mission' = {data.get('mission')!r}; expected one of "
            f"{sorted(FAMILIES)}, or followers with 'tvf'/'deployment' or 'output_error_final')"
        )
    return data


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def flatten_numbers(d: dict, prefix: str = "") -> dict[str, float | None]:
    """The numeric fields of ``d`` under dotted names, nested dicts included, in order.

    Nulls are kept (as None: a metric that could not be computed); non-finite numbers
    become None; booleans, strings, lists and the follower ``id`` are left out.
    """
    flat: dict[str, float | None] = {}
    for key, v in d.items():
        name = f"{prefix}{key}"
        if not prefix and key == "id":
            continue
        if isinstance(v, dict):
            flat.update(flatten_numbers(v, name + "."))
        elif v is None:
            flat[name] = None
        elif _number(v):
            flat[name] = v if math.isfinite(v) else None
    return flat


def compare_values(a: float | None, b: float | None) -> dict:
    """``{"a", "b", "diff": B - A, "ratio": |B| / |A|}``; diff/ratio None where undefined."""
    known = a is not None and b is not None
    return {"a": a, "b": b, "diff": b - a if known else None, "ratio": abs(b) / abs(a) if known and a != 0 else None}


def _compare_flat(fa: dict, fb: dict) -> tuple[list[dict], list[str], list[str]]:
    rows = [{"metric": m, **compare_values(fa[m], fb[m])} for m in fa if m in fb]
    return rows, [m for m in fa if m not in fb], [m for m in fb if m not in fa]


def compare_runs(metrics_a: dict, metrics_b: dict, *, labels: tuple[str, str] = ("A", "B")) -> dict:
    """Compare two ``metrics.json`` dictionaries of the same family (B against A).

    ``labels`` name the runs in error messages (the CLI passes the directories).

    Returns
    -------
    dict
        ``ratio`` (the string ``"|B| / |A|"``), ``family``, ``a``/``b`` (``status``,
        ``family``, ``followers``: count, ``source``: ``simulation`` or ``flight log``, ``log`` and
        ``not_in_log``: the metrics a flight log cannot give, null in an imported run), ``summary`` (rows ``{"metric", "a", "b", "diff",
        "ratio"}``), ``summary_only_in_a``/``_b`` (metric names), ``followers`` (one per
        follower both runs have, in A's order: ``id``, ``kind_a``, ``kind_b``, ``metrics``
        (rows as in ``summary``), ``only_in_a``/``only_in_b``), ``followers_only_in_a``/``_b``
        (ids) and ``follower_counts_differ``.

    Raises
    ------
    FormationError
        The runs are of different families (missions: a chapter-2 mission against a chapter-4 run, say).
    """
    fam_a, fam_b = run_family(metrics_a), run_family(metrics_b)
    la, lb = labels
    if fam_a != fam_b:

        def name(f):
            return FAMILIES.get(f, "of no known family")

        raise FormationError(
            f"cannot compare runs of different families: {la} is {name(fam_a)}, "
            f"{lb} is {name(fam_b)}; compare runs of one mission (chapter 2 with chapter 2, chapter 3 with "
            "chapter 3, chapter 4 with chapter 4)"
        )
    fa = {f["id"]: f for f in metrics_a.get("followers", [])}
    fb = {f["id"]: f for f in metrics_b.get("followers", [])}
    followers = []
    for fid, ra in fa.items():
        if fid not in fb:
            continue
        rb = fb[fid]
        rows, only_a, only_b = _compare_flat(flatten_numbers(ra), flatten_numbers(rb))
        followers.append(
            {
                "id": fid,
                "kind_a": ra.get("kind"),
                "kind_b": rb.get("kind"),
                "metrics": rows,
                "only_in_a": only_a,
                "only_in_b": only_b,
            }
        )
    summary, s_only_a, s_only_b = _compare_flat(
        flatten_numbers(metrics_a.get("summary") or {}), flatten_numbers(metrics_b.get("summary") or {})
    )

    def side(m: dict) -> dict:
        # a run imported from a flight log (``formationkit import``) says so, with the metrics it cannot hold
        source = m.get("source") if isinstance(m.get("source"), dict) else {}
        return {
            "status": m.get("status"),
            "family": fam_a,
            "followers": len(m.get("followers", [])),
            "source": source.get("kind", "simulation"),
            "log": source.get("log"),
            "not_in_log": list(source.get("not_in_a_log", [])),
        }

    return {
        "ratio": RATIO,
        "family": fam_a,
        "a": side(metrics_a),
        "b": side(metrics_b),
        "summary": summary,
        "summary_only_in_a": s_only_a,
        "summary_only_in_b": s_only_b,
        "followers": followers,
        "followers_only_in_a": [i for i in fa if i not in fb],
        "followers_only_in_b": [i for i in fb if i not in fa],
        "follower_counts_differ": len(fa) != len(fb),
    }
