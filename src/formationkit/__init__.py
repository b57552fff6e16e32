"""formationkit: design, check and simulate cooperative formation control (Allam 2021).

The public API, in the order of the pipeline::

    scenario = load_scenario("ch4-ex1")      # validated, frozen
    plan = design(scenario)                  # assumptions checked, gains designed
    trajectory = simulate(plan)              # xarray Dataset + status
    metrics = evaluate(trajectory)           # numbers only
    plot_run(trajectory.dataset, "figures")  # PNG figures

Names are imported lazily (PEP 562), so ``import formationkit`` stays fast and
the command line starts quickly.
"""

from __future__ import annotations

from .exports import lazy_exports

__version__ = "0.1.0"

_EXPORTS = {
    "load_scenario": "formationkit.scenarios.load",
    "list_scenarios": "formationkit.scenarios.load",
    "Scenario": "formationkit.scenarios.schema",
    "design": "formationkit.synthesis.plan",
    "Plan": "formationkit.synthesis.plan",
    "Gains": "formationkit.synthesis.plan",
    "Diagnostics": "formationkit.synthesis.plan",
    "with_network": "formationkit.synthesis.plan",
    "simulate": "formationkit.sim.simulate",
    "Simulator": "formationkit.sim.simulator",
    "Observation": "formationkit.sim.simulator",
    "Trajectory": "formationkit.sim.trajectory",
    "evaluate": "formationkit.analysis.metrics",
    "Metrics": "formationkit.analysis.metrics",
    "plot_run": "formationkit.viz.figures",
    "animate_run": "formationkit.viz.animation",
    "RunDirectory": "formationkit.io.run_directory",
    "MissionKind": "formationkit.enums",
    "FigureSet": "formationkit.enums",
    "register_plant": "formationkit.plants.registry",
    "PlantEntry": "formationkit.plants.registry",
    "Signal": "formationkit.plants.base",
    "Topology": "formationkit.graphs",
    "LinearAgent": "formationkit.dynamics.linear",
    "Formation": "formationkit.shapes.offsets",
    "FormationError": "formationkit.errors",
    "ScenarioError": "formationkit.errors",
    "AssumptionError": "formationkit.errors",
    "DesignError": "formationkit.errors",
    "SimulationError": "formationkit.errors",
    "TopologyError": "formationkit.errors",
    "ModelError": "formationkit.errors",
}

__all__, __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
