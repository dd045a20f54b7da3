"""coopsim.run and coopsim.sweep against the CLI, bit for bit; shapes; errors."""

import json
import subprocess

import numpy as np
import pytest

import coopsim


def without_wall_time(doc):
    """A result or sweep document with its wall times (the one field that differs between
    two runs of the same scenario) removed."""
    if isinstance(doc, dict):
        return {k: without_wall_time(v) for k, v in doc.items() if k != "wall_time_s"}
    if isinstance(doc, list):
        return [without_wall_time(v) for v in doc]
    return doc


def cli_json(coopsim_bin, *args):
    out = subprocess.run([coopsim_bin, *args], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


@pytest.mark.parametrize("name", coopsim.presets())
def test_every_preset_equals_the_cli_bit_for_bit(coopsim_bin, name):
    # json.loads of both documents: Python's float parsing is exact, so equal dicts mean
    # equal bits (the CLI and the binding both write serde_json's shortest round-trip form).
    cli = cli_json(coopsim_bin, "run", "--preset", name)
    mine = json.loads(coopsim.run(name).to_json())
    assert without_wall_time(mine) == without_wall_time(cli)


def test_a_sweep_equals_the_cli(coopsim_bin, tmp_path):
    spec = {
        "sweep": {
            "base": {"preset": "consistent", "overrides": {"/sim/duration": 0.4}},
            "grid": [{"path": "/object/mass", "values": [1.0, 2.0, 3.5]},
                     {"path": "/controller/kp_ori", "values": [100.0, 400.0]}],
        }
    }
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps(spec))
    cli = cli_json(coopsim_bin, "sweep", str(path), "--threads", "2")
    mine = coopsim.sweep(spec, threads=2, progress=False)
    assert without_wall_time(mine.to_dict()) == without_wall_time(cli)
    assert mine.runs == 6 and mine.succeeded == 6
    # lanes change nothing but speed.
    alone = coopsim.sweep(spec, lanes=1, threads=1, progress=False)
    assert without_wall_time(alone.to_dict()) == without_wall_time(cli)


def test_series_shapes_and_dtypes():
    s = coopsim.Scenario.preset("panda_pair").with_overrides({"/sim/duration": 0.2, "/sim/record_dt": 0.01})
    r = coopsim.run(s)
    n = sum(a["n"] for a in r.arms)
    samples = len(r.to_dict()["series"])
    assert samples == 21
    for name, (shape, _) in coopsim.SERIES.items():
        a = getattr(r, name)
        assert a.dtype == np.float64, name
        expected = tuple(samples if d == "N" else n if d == "n" else int(d)
                         for d in shape.strip("()").replace(" ", "").split(",") if d)
        assert a.shape == expected, name
        assert not a.flags.writeable
    doc = r.to_dict()
    assert np.array_equal(r.q[7], doc["series"][7]["q"])
    assert np.array_equal(r.h_int[-1], doc["summary"]["final"]["h_int"])
    assert r.t[-1] == pytest.approx(0.2, abs=0.0)


def test_scenario_error_names_the_field_as_the_cli_does(coopsim_bin, tmp_path):
    bad = coopsim.Scenario.preset("consistent").to_dict()
    bad["object"]["mass"] = -1.0
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    cli = subprocess.run([coopsim_bin, "run", str(path)], capture_output=True, text=True)
    assert cli.returncode == 2
    with pytest.raises(coopsim.ScenarioError) as e:
        coopsim.Scenario.from_dict(bad).check()
    assert e.value.field == "/object/mass"
    # The CLI prints "invalid scenario PATH:" and then the same lines.
    assert cli.stderr.strip().endswith(str(e.value))
    with pytest.raises(coopsim.ScenarioError) as e:
        coopsim.Scenario.preset("consistent").with_overrides({"/arms/0/q0": [0.0, 1.0]}).check()
    assert e.value.field == "/arms/0/q0"
    with pytest.raises(coopsim.ScenarioError) as e:
        coopsim.Scenario.preset("consistent").with_overrides({"/no/such": 1})
    assert e.value.field == "/no/such"
    with pytest.raises(coopsim.ScenarioError) as e:
        coopsim.Scenario.from_json("{ not json")
    assert e.value.field == ""


def test_load_reads_urdf_files_relative_to_the_scenario(tmp_path):
    import pathlib
    urdf = pathlib.Path(__file__).resolve().parents[2] / "wasm-sim" / "src" / "model" / "robots" / "panda.urdf"
    s = coopsim.Scenario.preset("panda_pair").to_dict()
    (tmp_path / "arm.urdf").write_text(urdf.read_text())
    s["arms"][0]["model"] = {"urdf_file": "arm.urdf", "base_link": "panda_link0", "tip_link": "panda_link8"}
    (tmp_path / "s.json").write_text(json.dumps(s))
    loaded = coopsim.Scenario.load(tmp_path / "s.json")
    model = loaded.to_dict()["arms"][0]["model"]
    assert model["urdf"] == urdf.read_text() and "urdf_file" not in model
    s["arms"][0]["model"]["urdf_file"] = "missing.urdf"
    (tmp_path / "s.json").write_text(json.dumps(s))
    with pytest.raises(coopsim.ScenarioError) as e:
        coopsim.Scenario.load(tmp_path / "s.json")
    assert e.value.field == "/arms/0/model/urdf_file"
