"""The one plug-in loader: names, import paths, clear errors, the process cache, declared protocols."""

from __future__ import annotations

import pytest

from forecaster.api import LoggedFutureForecaster
from forecaster.registry import available_forecasters, checkpoint_id, load_forecaster
from testbed import plugins
from testbed.control import load_controller


def test_unknown_forecaster_lists_the_valid_names():
    with pytest.raises(ValueError, match=r"unknown forecaster 'nope'.*cv-noise.*oracle.*static"):
        load_forecaster("nope")
    with pytest.raises(ValueError, match=r"unknown forecaster 'nope'; registered names: .*cv"):
        plugins.check_names(["nope"])


def test_import_path_with_a_missing_module_names_it():
    with pytest.raises(ValueError, match=r"cannot import module 'no_such_pkg\.mod'"):
        load_forecaster("no_such_pkg.mod:Thing")
    with pytest.raises(ValueError, match=r"controller 'no_such_pkg\.mod:Thing': cannot import module 'no_such_pkg\.mod'"):
        load_controller("no_such_pkg.mod:Thing")
    with pytest.raises(ValueError, match=r"module 'forecaster\.models\.baselines' has no attribute 'Nope'"):
        load_forecaster("forecaster.models.baselines:Nope")


def test_unknown_controller_lists_the_valid_names():
    with pytest.raises(ValueError, match=r"unknown controller 'nope'.*mpc.*straight"):
        load_controller("nope")


def test_process_cache_returns_the_same_object():
    assert plugins.forecaster("cv") is plugins.forecaster("cv")
    assert plugins.controller("straight") is plugins.controller("straight")
    assert plugins.controller("straight") is not plugins.controller("straight", (("speed_mps", 0.5),))


def test_every_registered_forecaster_has_a_checkpoint_id():
    for name in available_forecasters():
        f = plugins.forecaster(name)
        cid = checkpoint_id(f)
        assert isinstance(cid, str) and len(cid) == 16, name


def test_only_the_oracles_declare_they_use_the_logged_future():
    declared = {n for n in available_forecasters() if isinstance(plugins.forecaster(n), LoggedFutureForecaster)}
    assert declared == {"oracle", "oracle-dense"}


def test_an_oracle_whose_step_does_not_divide_0_4_s_fails_in_the_loop_naming_it():
    from forecaster.api import ForecasterError
    from forecaster.models.baselines import DenseOracle
    from testbed.control.straight import StraightController
    from testbed.runs.cases import case_record, jumping_box_case

    class Odd(DenseOracle):
        name, future_dt_s = "odd", 0.3

    with pytest.raises(ForecasterError, match=r"'odd': future_dt_s = 0.3: .*does not divide the forecasting step 0.4"):
        case_record(jumping_box_case(), StraightController(), forecaster=Odd())
