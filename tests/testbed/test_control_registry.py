"""load_controller and the straight baseline."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.control import Controller, load_controller
from testbed.runs import cases
from testbed.control.straight import StraightController, StraightOptions


class TeamPlanner:
    """A minimal third-party controller, loaded by import path."""

    name = "team"

    def __init__(self, speed: float = 0.5):
        self.speed = speed

    def reset(self, scenario, scene) -> None:
        pass

    def act(self, observation, forecast):
        return self.speed, 0.0


def test_names_and_import_path():
    assert isinstance(load_controller("straight"), StraightController)
    team = load_controller(f"{__name__}:TeamPlanner", speed=0.7)
    assert isinstance(team, Controller) and team.speed == 0.7


@pytest.mark.parametrize("bad", ["nope", "", "module_only:", ":Cls"])
def test_unknown_name_lists_valid_names(bad):
    with pytest.raises(ValueError, match="mpc.*straight|package.module:ClassName"):
        load_controller(bad)


def test_missing_class_in_module():
    with pytest.raises(ValueError, match="has no attribute"):
        load_controller(f"{__name__}:NoSuchPlanner")


def test_straight_options_validated():
    with pytest.raises(ValueError, match="speed_mps"):
        StraightOptions(speed_mps=-1.0)
    with pytest.raises(ValueError, match="valid options"):
        load_controller("straight", sped=1.0)


def test_straight_stops_for_head_on_pedestrian():
    res = cases.run_case(cases.head_on_case("cv"), load_controller("straight", stop_radius_m=0.5))
    stopped = res.commands[:, 0] == 0.0
    assert stopped.any()  # it stops once the pedestrian is within the radius ...
    first = int(np.argmax(stopped))
    assert res.surface_distance()[first, 0] < 0.5 + 0.2  # ... (within one step of motion)


def test_straight_reaches_goal_in_open_plaza():
    case = cases.head_on_case("cv")
    case.truth = []
    res = cases.run_case(case, load_controller("straight"))
    assert res.reached_goal()
