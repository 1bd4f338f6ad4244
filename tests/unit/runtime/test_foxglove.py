"""Foxglove-ready channels: Foxglove's schema names and shapes in JSON, checked against the official schemas
(../shared/foxglove-schemas/, MIT), and carrying the same data as the agpf channels they come from."""

import json
import os
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from runtime.mcap_io import read_messages
from runtime.foxglove import SCHEMA_NAMES
from tests.harness import ROOT, run_cli

GOLDEN = ROOT / "tests" / "data" / "golden_dyn1.mcap"


def _reference_dir() -> Path | None:
    """The team's reference folder beside the checkout (or AGPF_REFERENCE_DIR, or this machine's copy)."""
    for base in (os.environ.get("AGPF_REFERENCE_DIR"), ROOT.parent / "shared", "/work/shared"):
        if base and (Path(base) / "foxglove-schemas" / "LaserScan.json").is_file():
            return Path(base) / "foxglove-schemas"
    return None


SCHEMA_DIR = _reference_dir()
needs_schemas = pytest.mark.skipif(SCHEMA_DIR is None, reason="Foxglove's schemas (../shared/foxglove-schemas) "
                                                              "are not beside this checkout")


def official_validator(name: str):
    schema = json.loads((SCHEMA_DIR / f"{name.split('.', 1)[1]}.json").read_text())
    assert schema["title"] == name
    cls = jsonschema.validators.validator_for(schema)
    return cls(schema, format_checker=cls.FORMAT_CHECKER)


def assert_foxglove_channels_valid(path) -> dict[str, int]:
    """Every foxglove/... message validates against Foxglove's schema of its channel's schema name."""
    if SCHEMA_DIR is None:
        pytest.skip("Foxglove's schemas are not beside this checkout")
    validators = {name: official_validator(name) for name in SCHEMA_NAMES}
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if not channel.topic.startswith("foxglove/"):
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json", channel.topic
            assert schema.name in validators, schema.name
            payload = json.loads(message.data)
            errors = sorted(validators[schema.name].iter_errors(payload), key=str)
            assert not errors, f"{channel.topic}: {errors[0].message} at {list(errors[0].absolute_path)}"
            counts[schema.name] = counts.get(schema.name, 0) + 1
    assert set(counts) == set(SCHEMA_NAMES), counts
    return counts


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("fox") / "dyn1_foxglove.mcap"
    code, result, err = run_cli("export", GOLDEN, "--foxglove", "--out", out)
    assert code == 0, err
    return out, result


@needs_schemas
def test_exported_channels_validate_against_the_official_schemas(exported):
    out, result = exported
    counts = assert_foxglove_channels_valid(out)
    assert sum(counts.values()) == result["foxglove_messages"] > 0


def _by_topic(path):
    out: dict[str, list] = {}
    for topic, log_ns, _pub, data, _schema in read_messages(path):
        out.setdefault(topic, []).append((log_ns, json.loads(data)))
    return out


def test_foxglove_messages_carry_the_recorded_data(exported):
    out, _ = exported
    topics = _by_topic(out)
    states, tfs = topics["agpf/uav0/vehicle/state"], topics["foxglove/tf"]
    assert len(states) == len(tfs)
    for (t_state, state), (t_tf, tf) in zip(states, tfs):
        assert t_state == t_tf and tf["child_frame_id"] == "uav0" and tf["parent_frame_id"] == "world"
        assert [tf["translation"][k] for k in "xyz"] == pytest.approx(state["position"])
        assert tf["timestamp"]["sec"] * 10**9 + tf["timestamp"]["nsec"] == t_tf  # {sec, nsec} of the log time
        q = tf["rotation"]
        assert q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2 == pytest.approx(1.0)
    scans, lasers = topics["agpf/uav0/sensor/scan"], topics["foxglove/uav0/scan"]
    assert len(scans) == len(lasers)
    for (_, scan), (_, laser) in zip(scans, lasers):
        assert laser["ranges"] == [0.0 if r is None else r for r in scan["ranges"]]
        assert laser["start_angle"] == scan["angle_min_rad"]
        assert [laser["pose"]["position"][k] for k in "xyz"] == scan["position"]
    # dyn1: its sphere moves, so it is drawn from sim/truth where it is at each moment
    # (from the first world/known on: the scene knows an obstacle's size from the world)
    known_from = topics["agpf/uav0/world/known"][0][0]
    truth = [(t, msg) for t, msg in topics["agpf/sim/truth"] if t >= known_from]
    moving = [e for _, u in topics["foxglove/obstacles"] for e in u["entities"] if e["id"] == "moving/d1"]
    assert len(moving) == len(truth)
    first = next(o for o in truth[0][1]["obstacles"] if o["id"] == "d1")
    sphere = moving[0]["spheres"][0]
    assert [sphere["pose"]["position"][k] for k in "xyz"] == first["position"]
    assert sphere["size"]["x"] == pytest.approx(0.8)  # radius 0.4
    paths = topics["foxglove/uav0/global_path"]
    _, gp = topics["agpf/uav0/plan/global"][0]
    poses = paths[0][1]["poses"]
    assert [poses[0]["position"]["x"], poses[0]["position"]["y"]] == gp["path"][0]
    assert [poses[-1]["position"]["x"], poses[-1]["position"]["y"]] == gp["path"][-1]
    assert len(poses) <= 301


def test_static_obstacles_are_one_scene_entity_per_world(tmp_path):
    from runtime.foxglove import FoxgloveDeriver
    from shared.world.model import world_document

    doc = world_document("map3")
    [(topic, name, update)] = FoxgloveDeriver().derive("agpf/uav0/world/known", {"world": doc}, 1_500_000_000)
    assert topic == "foxglove/obstacles" and name == "foxglove.SceneUpdate"
    [entity] = update["entities"]
    shapes = sum(len(entity[k]) for k in ("cubes", "cylinders", "spheres"))
    assert shapes == len([o for o in doc["obstacles"] if "motion" not in o])
    assert entity["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    colors = {json.dumps(p["color"]) for k in ("cubes", "cylinders", "spheres") for p in entity[k]}
    assert len(colors) == 2  # known and unknown obstacles look different (map3 has both)


def test_a_malformed_message_has_no_foxglove_view():
    from runtime.foxglove import FoxgloveDeriver

    d = FoxgloveDeriver()
    assert d.derive("agpf/uav0/sensor/scan", {"ranges": "nope"}, 0) == []
    assert d.derive("agpf/uav0/vehicle/state", {"position": [1, 2]}, 0) == []
    assert d.derive("agpf/uav0/cmd/setpoint", {"position": [1, 2, 3]}, 0) == []
