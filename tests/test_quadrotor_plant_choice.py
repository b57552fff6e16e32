"""``quadrotor.plant = "rotorpy"`` is refused where only the built-in plant exists (waypoint-mode missions)."""

from __future__ import annotations

import pytest

from formationkit.errors import FormationError
from formationkit.scenarios.load import load_scenario
from formationkit.synthesis.plan import design


@pytest.mark.parametrize(
    "name, group, role", [("ch2-case1", 0, "chapter-2 leader"), ("ch3-ex2", 0, "chapter-3 quadrotor")]
)
def test_missions_refuse_the_rotorpy_plant_naming_the_key(name, group, role):
    sc = load_scenario(name, [f'groups[{group}].quadrotor.plant="rotorpy"'])
    with pytest.raises(FormationError, match=rf"groups\[{group}\]\.quadrotor\.plant = 'rotorpy': a {role}"):
        design(sc)
