"""The scenario file format version, and what the reader says about files of another layout
(``Scenario.to_dict()`` written as JSON). Core only: no TensorFlow, no matplotlib."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from moderl_ocp.envs import (
    ScenarioSpec,
    load_scenario_file,
    paper_scenario,
    resolve_scenario,
    save_scenario_file,
)
from moderl_ocp.envs.scenario_file import SCENARIO_FORMAT_VERSION

pytestmark = pytest.mark.core
SCHEMA = Path(__file__).resolve().parents[1] / "docs" / "scenario_schema.json"


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_files_are_written_with_the_current_version_and_read_back(tmp_path, suffix):
    spec = resolve_scenario("point_mass")
    path = save_scenario_file(spec, tmp_path / f"pm{suffix}")
    text = path.read_text()
    raw = json.loads(text) if suffix == ".json" else tomllib.loads(text)
    assert raw["format_version"] == SCENARIO_FORMAT_VERSION == 2
    assert load_scenario_file(path) == spec


def test_a_file_without_a_version_is_version_1_and_still_loads(tmp_path):
    spec = ScenarioSpec.from_scenario(paper_scenario())
    data = spec.to_dict()
    del data["format_version"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    assert load_scenario_file(path) == spec


@pytest.mark.parametrize(
    "version,match",
    [
        (3, r"format_version 3 is newer than this moderl_ocp reads \(1\.\.2\)"),
        (0, r"format_version must be an integer >= 1; got 0"),
        ("2", r"format_version must be an integer >= 1; got '2'"),
        (True, r"format_version must be an integer >= 1; got True"),
    ],
)
def test_a_version_the_reader_does_not_know_is_refused(tmp_path, version, match):
    data = resolve_scenario("paper").to_dict()
    data["format_version"] = version
    path = tmp_path / "v.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=match) as err:
        load_scenario_file(path)
    assert str(path) in str(err.value)


def test_scenario_to_dict_as_json_is_refused_with_the_function_that_writes_a_file(tmp_path):
    path = tmp_path / "sc.json"
    path.write_text(json.dumps(paper_scenario().to_dict()))
    with pytest.raises(ValueError) as err:
        load_scenario_file(path)
    msg = str(err.value)
    assert "unknown top-level keys" in msg
    assert "this looks like Scenario.to_dict(), which is not a scenario file" in msg
    assert "save_scenario_file(ScenarioSpec.from_scenario(scenario), path)" in msg
    # following the advice gives a file that loads as the same scenario
    fixed = save_scenario_file(ScenarioSpec.from_scenario(paper_scenario()), tmp_path / "ok.json")
    assert load_scenario_file(fixed).scenario == paper_scenario()


def test_a_missing_table_names_the_writer_too(tmp_path):
    path = tmp_path / "half.toml"
    path.write_text('system = "quadcopter"\n[task]\nname = "x"\n')
    with pytest.raises(ValueError, match=r"missing the top-level tables \['world'\]; write a "):
        load_scenario_file(path)


def test_the_cli_refusal_names_the_writer(tmp_path):
    path = tmp_path / "sc.json"
    path.write_text(json.dumps(paper_scenario().to_dict()))
    done = subprocess.run(
        [sys.executable, "-m", "moderl_ocp.cli", "solve", "--model", "x", "--help"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0  # the CLI itself starts on the core install
    done = subprocess.run(
        [sys.executable, "-m", "moderl_ocp.cli", "rollout", "--scenario", str(path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    assert "save_scenario_file(ScenarioSpec" in done.stderr
    assert "Traceback" not in done.stderr


def test_the_schema_knows_the_version():
    schema = json.loads(SCHEMA.read_text())
    prop = schema["properties"]["format_version"]
    assert prop["enum"][-1] == SCENARIO_FORMAT_VERSION and prop["default"] == 1
