"""The public API named in formationkit.__all__ resolves, and the README's Python example runs."""

from __future__ import annotations

import formationkit as fk


def test_every_public_name_resolves():
    for name in fk.__all__:
        assert getattr(fk, name) is not None, name


def test_readme_pipeline(tmp_path):
    scenario = fk.load_scenario("ch4-ex1").model_copy(
        update={"simulation": fk.load_scenario("ch4-ex1").simulation.model_copy(update={"t_end": 1.0})}
    )
    plan = fk.design(scenario)
    trajectory = fk.simulate(plan)
    metrics = fk.evaluate(trajectory)
    assert metrics.status["status"] == "finished"
    assert plan.design.topology_report.lambda0 > 0
    paths = fk.plot_run(trajectory.dataset, tmp_path)
    assert paths and all(p.exists() for p in paths)


def test_readme_scenario_example_designs():
    """The TOML example in README.md is a valid scenario (documentation that cannot rot)."""
    import tomllib
    from pathlib import Path

    from formationkit.scenarios.load import parse_scenario

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    plan = fk.design(parse_scenario(tomllib.loads(block), source="README.md"))
    assert plan.scenario.network is not None
    assert [c.cut_off for c in plan.design.diagnostics.no_spanning_tree] == [(4,), (2, 3, 4)]


SUBPACKAGES = ("analysis", "io", "network", "plants", "protocols", "scenarios", "sim", "synthesis", "viz")


def test_every_subpackage_export_resolves_to_its_defining_module():
    """The curated exports of the subpackages (lazy, PEP 562) name objects their own modules define."""
    import importlib

    for name in SUBPACKAGES:
        package = importlib.import_module(f"formationkit.{name}")
        assert package.__all__, name
        for attr in package.__all__:
            obj = getattr(package, attr)
            assert attr in dir(package)
            defined_in = getattr(obj, "__module__", "")
            assert defined_in.startswith(f"formationkit.{name}."), f"formationkit.{name}.{attr} is from {defined_in}"


def test_an_unknown_subpackage_name_is_an_attribute_error():
    import pytest

    import formationkit.network as network

    with pytest.raises(AttributeError, match="formationkit.network.*no_such_name"):
        network.no_such_name  # noqa: B018
