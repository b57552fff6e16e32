"""``ch4-ex3-switching`` is thesis-exact (issue 22): Example-2's printed parameters over Fig. 4.20's sequence.

Section 4.6: "We keep the same control design parameters (i.e., K, P, S, F, u_0(t), alpha) as in Example-2",
and the graph has no spanning tree during [30, 40 s], when agents 3 and 5 hear nobody (6 with them).  Checked on
the design (no simulation): the gains, alpha and tracking start are ch4-ex2's, the cut-off interval and its
agents are the thesis's, and the step satisfies the RK4 bound of the observer mode measured on the run.
"""

from __future__ import annotations

from formationkit.scenarios.load import load_scenario
from formationkit.synthesis.plan import design

#: ``|lambda| = |FC| (c_i + mu_i) d_i`` at its peak in ch4-ex3-switching with the tilt cone (7.91 s, follower 1,
#: measured on the run at 1 ms; see the scenario's description) [rad/s].
MEASURED_OBSERVER_MODE = 1328.0


def test_scenario_1_keeps_example_2s_printed_parameters():
    ex3, ex2 = load_scenario("ch4-ex3-switching"), load_scenario("ch4-ex2")
    assert ex3.gains == ex2.gains and ex3.protocol == ex2.protocol
    assert ex3.leader == ex2.leader and ex3.formation == ex2.formation and ex3.initial == ex2.initial
    assert ex3.protocol.start == 7.0 and ex3.protocol.alpha == 0.08
    assert set(ex3.gains.model_dump(exclude_none=True)) >= {"K", "Q", "F", "S"}


def test_agents_3_5_and_6_are_cut_off_during_30_to_40_s():
    plan = design(load_scenario("ch4-ex3-switching"))
    (interval,) = plan.design.diagnostics.no_spanning_tree
    d = interval.to_dict()
    assert (d["start"], d["end"]) == (30.0, 40.0)
    assert sorted(d["cut_off"]) == [3, 5, 6]
    assert set(plan.design.gains.given) >= {"K", "Q", "F", "S", "alpha"}


def test_the_step_keeps_rk4_stable_on_the_observer_mode():
    """2.5 ms has ``dt |lambda| = 3.3`` at the peak (beyond RK4's 2.785: it diverges at 7.72 s); the step chosen
    keeps the peak at half the limit or less."""
    dt = load_scenario("ch4-ex3-switching").simulation.dt
    assert dt * MEASURED_OBSERVER_MODE <= 0.5 * 2.785
    assert 0.0025 * MEASURED_OBSERVER_MODE > 2.785
