"""Scenario scripts: loading, option passing, and errors that name file and line."""

from pathlib import Path

import pytest

from testbed.scenario.spec import Scenario
from testbed.scenario.loader import IgnoredOptionWarning, ScenarioFileError, load_scenarios

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_circle_crossing_loads_with_options():
    s = load_scenarios(SCENARIOS / "circle_crossing.py", episodes=3, seed=5, scenes=None)
    assert [x.name for x in s] == ["circle_000", "circle_001", "circle_002"]
    assert s[0].seed == 5 and s[0].agent_source == "synthetic"


def test_import_error_names_file_and_line(tmp_path):
    p = tmp_path / "bad.py"
    p.write_text("import math\n\nx = 1 / 0\n")
    with pytest.raises(ScenarioFileError, match=r"bad.py:3: scenario file failed to import: ZeroDivisionError"):
        load_scenarios(p)
    p.write_text("def scenarios(:\n")
    with pytest.raises(ScenarioFileError, match=r"bad.py:1: .*SyntaxError"):
        load_scenarios(p)


def test_bad_contents(tmp_path):
    p = tmp_path / "s.py"
    p.write_text("x = 1\n")
    with pytest.raises(ScenarioFileError, match="defines no scenarios"):
        load_scenarios(p)
    p.write_text("def scenarios():\n    return [1]\n")
    with pytest.raises(ScenarioFileError, match="item 0 is int"):
        load_scenarios(p)
    p.write_text("def scenarios():\n    return []\n")
    with pytest.raises(ScenarioFileError, match="returned no scenario"):
        load_scenarios(p)
    p.write_text("from testbed import Scenario\n\ndef scenarios():\n    return [Scenario(name='a', scene_id='synthetic', agent_source='synthetic')]\n")
    with pytest.warns(IgnoredOptionWarning, match=r"ignores --episodes \(its scenarios\(\) takes no options\)"):
        assert len(load_scenarios(p, episodes=3, data="/nowhere")) == 1


def test_scenario_field_validation():
    with pytest.raises(ValueError, match="crowd_mode 'chaos'"):
        Scenario(name="x", scene_id="quad_0", crowd_mode="chaos")
    with pytest.raises(ValueError, match="duration_s must be > 0"):
        Scenario(name="x", scene_id="quad_0", duration_s=0)


def test_a_placed_episode_is_found_by_its_name_and_a_wrong_name_is_named(sdd_root):
    from testbed.scenario.loader import placed_scenario

    path = SCENARIOS / "sdd_crossings.py"
    full = load_scenarios(path, data=str(sdd_root), scenes=["hyang_8"], episodes=3)
    assert placed_scenario(path, full[2].name, str(sdd_root)) == full[2]  # the same episode as in a whole run
    with pytest.raises(ScenarioFileError, match="'hyang_8' is not a placed episode name"):
        placed_scenario(path, "hyang_8", str(sdd_root))
    wrong = "hyang_8_002_" + ("along" if full[2].name.endswith("_crossing") else "crossing")
    with pytest.raises(ScenarioFileError, match=f"no episode named '{wrong}' among scene hyang_8's first 3"):
        placed_scenario(path, wrong, str(sdd_root))
