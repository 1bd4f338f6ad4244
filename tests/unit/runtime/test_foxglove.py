"""Foxglove-ready channels: Foxglove's schema names and shapes in JSON, checked against the official schemas
(../shared/foxglove-schemas/, MIT), and carrying the same data as the agpf channels they come from."""

import json
import math
import os
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from runtime.mcap_io import read_messages
from runtime.foxglove import FLIGHT_SCHEMA, SCHEMA_NAMES
from tests.harness import ROOT, payload, run_cli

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


def proto_dicts(path) -> dict[str, list[dict]]:
    """Per foxglove/... topic in protobuf: each message decoded by its channel's FileDescriptorSet, as a dict with
    the proto field names (timestamps as {sec, nsec}, like the JSON form)."""
    from google.protobuf.json_format import MessageToDict
    from mcap_protobuf.decoder import DecoderFactory

    out: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [c.topic for c in reader.get_summary().channels.values() if c.message_encoding == "protobuf"]
        if not topics:
            return out
        for schema, channel, _message, proto in reader.iter_decoded_messages(topics=topics):
            if channel.message_encoding != "protobuf":
                continue
            assert channel.topic.startswith("foxglove/") and schema.encoding == "protobuf"
            assert proto.DESCRIPTOR.full_name == schema.name, (channel.topic, schema.name)
            d = MessageToDict(proto, preserving_proto_field_name=True, always_print_fields_with_no_presence=True)
            out.setdefault(channel.topic, []).append(_timestamps(d))
    return out


def _timestamps(d):
    """google.protobuf.Timestamp / Duration as MessageToDict writes them ("...Z", "1.5s") -> {sec, nsec}."""
    from datetime import datetime

    if isinstance(d, list):
        return [_timestamps(v) for v in d]
    if not isinstance(d, dict):
        return d
    out = {}
    for k, v in d.items():
        if k == "timestamp" and isinstance(v, str):
            whole, _, frac = v.rstrip("Z").partition(".")
            sec = int(datetime.fromisoformat(whole + "+00:00").timestamp())
            v = {"sec": sec, "nsec": int((frac or "0").ljust(9, "0"))}
        elif k == "lifetime" and isinstance(v, str):
            seconds = float(v.rstrip("s"))
            v = {"sec": int(seconds), "nsec": round((seconds - int(seconds)) * 1e9)}
        out[k] = _timestamps(v)
    return out


def assert_foxglove_channels_valid(path, cloud: bool = False) -> dict[str, int]:
    """Every foxglove/... message is valid: a JSON one against Foxglove's published JSON Schema of its channel's
    schema name, a protobuf one decoded by the FileDescriptorSet of its channel (the SDK's, Foxglove's own).
    Every schema is there (the point cloud only with `cloud`: a 3-D LiDAR's flight)."""
    if SCHEMA_DIR is None:
        pytest.skip("Foxglove's schemas are not beside this checkout")
    validators = {name: official_validator(name) for name in SCHEMA_NAMES}
    validators["agpf.FlightStatus"] = jsonschema.Draft7Validator(FLIGHT_SCHEMA)  # ours: for the plots
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if not channel.topic.startswith("foxglove/") or channel.message_encoding == "protobuf":
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json", channel.topic
            assert schema.name in validators, schema.name
            payload = json.loads(message.data)
            errors = sorted(validators[schema.name].iter_errors(payload), key=str)
            assert not errors, f"{channel.topic}: {errors[0].message} at {list(errors[0].absolute_path)}"
            counts[schema.name] = counts.get(schema.name, 0) + 1
    names = {}
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is not None:
        names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    for topic, messages in proto_dicts(path).items():
        counts[names.get(topic, topic)] = counts.get(names.get(topic, topic), 0) + len(messages)
    assert set(counts) == {*SCHEMA_NAMES, "agpf.FlightStatus"} - (set() if cloud else {"foxglove.PointCloud"}), counts
    return counts


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The golden dyn1 with the Foxglove channels in JSON (readable here, and checked by Foxglove's JSON Schemas)."""
    out = tmp_path_factory.mktemp("fox") / "dyn1_foxglove.mcap"
    code, result, err = run_cli("export", GOLDEN, "--foxglove", "--foxglove-encoding", "json", "--out", out)
    assert code == 0, err
    return out, result


@pytest.fixture(scope="module")
def exported_protobuf(tmp_path_factory):
    """The same in protobuf (the recorder's default)."""
    out = tmp_path_factory.mktemp("fox") / "dyn1_foxglove_pb.mcap"
    code, result, err = run_cli("export", GOLDEN, "--foxglove", "--out", out)
    assert code == 0, err
    return out, result


def _essence(d: dict):
    """What a Foxglove message says, in numbers and names: equal for its JSON and its protobuf form."""
    def xyz(v):
        return [round(float(v.get(k, 0.0)), 9) for k in ("x", "y", "z", "w") if k in v or k != "w"]
    if "child_frame_id" in d:
        return d["timestamp"], d["child_frame_id"], xyz(d["translation"]), xyz(d["rotation"])
    if "ranges" in d:
        return d["timestamp"], [round(r, 6) for r in d["ranges"]], round(d["start_angle"], 9), xyz(d["pose"]["position"])
    if "poses" in d:
        return d["timestamp"], [xyz(p["position"]) for p in d["poses"]]
    return ([(x["id"], x["type"] in (1, "ALL")) for x in d["deletions"]],
            [(e["id"], e["timestamp"], {k: len(e[k]) for k in ("cubes", "spheres", "cylinders", "arrows", "texts")},
              [t["text"] for t in e["texts"]],
              [xyz(p["pose"]["position"]) + [round(float(p["color"][c]), 9) for c in "rgba"]
               for k in ("cubes", "spheres") for p in e[k]]) for e in d["entities"]])


def test_protobuf_channels_say_what_the_json_ones_say(exported, exported_protobuf):
    json_topics = _by_topic(exported[0])
    proto = proto_dicts(exported_protobuf[0])
    assert set(proto) == {t for t in json_topics if t.startswith("foxglove/") and t != "foxglove/uav0/flight"}
    for topic, messages in proto.items():
        assert len(messages) == len(json_topics[topic]), topic
        for mine, theirs in zip(messages, json_topics[topic]):
            assert _essence(mine) == _essence(theirs[1]), topic
    assert exported_protobuf[1]["foxglove_messages"] == exported[1]["foxglove_messages"]


@needs_schemas
def test_protobuf_export_is_valid_too(exported_protobuf):
    counts = assert_foxglove_channels_valid(exported_protobuf[0])
    assert sum(counts.values()) == exported_protobuf[1]["foxglove_messages"]


@needs_schemas
def test_exported_channels_validate_against_the_official_schemas(exported):
    out, result = exported
    counts = assert_foxglove_channels_valid(out)
    assert sum(counts.values()) == result["foxglove_messages"] > 0


def _by_topic(path):
    out: dict[str, list] = {}
    for topic, log_ns, _pub, data, _schema in read_messages(path):
        out.setdefault(topic, []).append((log_ns, payload(topic, data)))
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


def test_markers_show_the_vehicle_target_mode_tracks_and_u_do_while_avoiding(exported):
    out, _ = exported
    topics = _by_topic(out)
    entities: dict[str, list] = {}
    deleted = []
    for _, update in topics["foxglove/uav0/markers"]:
        for e in update["entities"]:
            entities.setdefault(e["id"], []).append(e)
        deleted += [d["id"] for d in update["deletions"]]
    states, plans = topics["agpf/uav0/vehicle/state"], topics["agpf/uav0/plan/local"]
    span_s = (states[-1][0] - states[0][0]) / 1e9
    assert abs(len(entities["vehicle"]) - span_s) <= 2  # once a second: the transforms move it
    for e in entities["vehicle"]:
        [arrow], [body] = e["arrows"], e["spheres"]
        assert e["frame_id"] == "uav0" and e["frame_locked"]  # in the vehicle's frame: +x is its heading
        assert arrow["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        assert body["size"]["x"] == pytest.approx(0.6)  # the vehicle's 0.3 m radius
    assert [e["texts"][0]["text"].split(" | ")[0] for e in entities["status"]] == [p["mode"] for _, p in plans]
    targets = [p["local_target"] for _, p in plans]
    drawn = [[e["spheres"][0]["pose"]["position"][k] for k in "xy"] if e["spheres"] else None
             for e in entities["target"]]
    assert drawn == targets
    avoiding = [p for _, p in plans if p["mode"] == "AVOID_DYNAMIC"]
    assert avoiding, "dyn1's golden recording has AVOID_DYNAMIC cycles"
    assert 0 < len(entities["u_do"]) <= len(avoiding) and "u_do" in deleted  # drawn while avoiding, then gone
    cells = entities["u_do"][0]["cubes"]
    assert len(cells) == 400 and len({json.dumps(c["color"]) for c in cells}) > 10  # a field, not one colour
    first_tracks = topics["agpf/uav0/perception/tracks"][0][0]
    assert len(entities["tracks"]) == len([ns for ns, _ in plans if ns >= first_tracks])  # with each plan
    assert any(e["arrows"] for e in entities["tracks"])  # the moving sphere's velocity
    moving = [e["arrows"][0] for e in entities["heading"] if e["arrows"]]
    assert len(moving) > len(entities["heading"]) / 2  # the vehicle's velocity, 1 s of it, while it flies
    assert all(0.05 < a["shaft_length"] + a["head_length"] < 3.0 for a in moving)


def test_the_band_tracks_and_the_off_band_movers_are_both_drawn_one_message_not_replacing_the_other():
    from runtime.foxglove import FoxgloveDeriver

    d = FoxgloveDeriver()
    band = {"stamp": 1.0, "seq": 1, "inputs": {"scan": {"stamp": 1.0, "seq": 1}},
            "tracks": [{"id": "p1", "position": [1, 2], "velocity": [0, 1], "radius_m": 0.3}]}
    above = {"stamp": 1.0, "seq": 2, "inputs": {"cloud": {"stamp": 1.0, "seq": 1}}, "tracks": [
        {"id": "a1", "position": [3, 2], "velocity": [1, 0], "radius_m": 0.3, "z_range_m": [4.0, 4.6]},
        {"id": "a2", "position": [5, 2], "velocity": [1, 0], "radius_m": 0.3}]}  # no points seen of its height yet
    assert d.derive("agpf/uav0/perception/tracks", band, 0) == []
    assert d.derive("agpf/uav0/perception/tracks", above, 0) == []
    assert d.derive("agpf/uav0/perception/tracks", {**band, "seq": 3}, 0) == []  # the next scan's
    plan = {"mode": "FOLLOW_GLOBAL", "local_path": [[0, 0], [1, 0]], "local_target": [1, 0]}
    [(_, _, markers)] = [o for o in d.derive("agpf/uav0/plan/local", plan, 0) if o[0] == "foxglove/uav0/markers"]
    [tracks] = [e for e in markers["entities"] if e["id"] == "tracks"]
    heights = sorted(round(c["pose"]["position"]["z"], 2) for c in tracks["cylinders"])
    assert heights == [d.altitude_m, d.altitude_m, 4.3]  # p1 and a2 at the altitude, a1 where its points are


def test_a_malformed_state_does_not_hide_the_local_plan():
    from runtime.foxglove import FoxgloveDeriver

    d = FoxgloveDeriver()
    assert d.derive("agpf/uav0/vehicle/state", {"position": [1, 2]}, 0) == []  # not a position
    plan = {"mode": "FOLLOW_GLOBAL", "local_path": [[0, 0], [1, 0]], "local_target": [1, 0]}
    topics = [topic for topic, _, _ in d.derive("agpf/uav0/plan/local", plan, 0)]
    assert topics == ["foxglove/uav0/local_path", "foxglove/uav0/markers"]


def test_playback_follows_the_apps_play_pause_speed_and_seek():
    import foxglove.websocket as ws

    from agpf.view.server import Playback

    msgs = [("agpf/sim/clock", 1_000_000_000 + i * 100_000_000, b"{}") for i in range(50)]  # 5 s
    player = Playback(msgs)

    class Request:
        def __init__(self, command, speed=1.0, seek=None):
            self.playback_command, self.playback_speed, self.seek_time, self.request_id = command, speed, seek, "r"

    state = player.on_playback_control_request(Request(ws.PlaybackCommand.Pause))
    assert state.status == ws.PlaybackStatus.Paused and state.request_id == "r"
    paused_at = player.now_ns()
    assert player.now_ns() == paused_at  # paused: the time stands
    state = player.on_playback_control_request(Request(ws.PlaybackCommand.Play, speed=2.0, seek=3_000_000_000))
    assert state.did_seek and state.playback_speed == 2.0
    assert state.current_time == pytest.approx(3_000_000_000, abs=20_000_000)
    assert player._seek_to == 3_000_000_000
    state = player.on_playback_control_request(Request(ws.PlaybackCommand.Play, seek=99_000_000_000))
    assert state.current_time == player.end_ns  # a seek past the end stops at the end


def test_flight_status_gives_speed_and_clearance_against_the_simulated_world(exported):
    out, _ = exported
    topics = _by_topic(out)
    flights, truths = topics["foxglove/uav0/flight"], topics["agpf/sim/truth/uav0"]
    by_stamp = {truth["stamp"]: truth for _, truth in truths}
    span_s = truths[-1][1]["stamp"] - truths[0][1]["stamp"]
    assert 2.5 * span_s <= len(flights) <= 5 * span_s + 1  # at most 5 Hz of sim time (every 0.2 s or later)
    for _, f in flights:
        truth = by_stamp[f["stamp"]]
        assert f["speed_mps"] == pytest.approx(math.hypot(*truth["velocity"][:2]))
        parts = [d for d in (f["clearance_static_m"], f["clearance_moving_m"]) if d is not None]
        assert f["against"] == "world" and f["clearance_m"] == min(parts)  # dyn1: one moving sphere, no static
    aloft = [f["clearance_m"] for _, f in flights if f["altitude_m"] > 1.0]
    assert aloft and 0.3 < min(aloft) < 5.0  # dyn1's flight: near its obstacles, never into them


@pytest.fixture(scope="module")
def beam_vlp16_recording(tmp_path_factory):
    """`agpf sim --world beam` with a VLP-16, recorded (flown once for both encodings)."""
    out = tmp_path_factory.mktemp("beam") / "beam.mcap"
    code, _, err = run_cli("sim", "--world", "beam", "--set", "lidar.model=vlp16", "--record", out)
    assert code == 0, err
    return out


@needs_schemas
@pytest.mark.parametrize("encoding", ["json", "protobuf"])
def test_a_3d_lidars_cloud_is_a_valid_foxglove_point_cloud_at_its_pose(tmp_path, beam_vlp16_recording, encoding):
    from runtime.foxglove import CLOUD_POINTS

    out = beam_vlp16_recording
    if encoding == "json":
        exported = tmp_path / "beam_json.mcap"
        code, _, err = run_cli("export", out, "--foxglove", "--foxglove-encoding", "json", "--out", exported)
        assert code == 0, err
        out = exported
    counts = assert_foxglove_channels_valid(out, cloud=True)
    assert counts["foxglove.PointCloud"] >= 50  # 5 Hz over a 25 s flight
    if encoding == "protobuf":
        return
    import base64

    clouds = [(log_ns, json.loads(data)) for topic, log_ns, _, data, _ in read_messages(out)
              if topic == "foxglove/uav0/cloud"]
    _, first = clouds[len(clouds) // 3]
    points = np.frombuffer(base64.b64decode(first["data"]), dtype="<f4").reshape(-1, 3)
    assert 0 < len(points) <= CLOUD_POINTS and first["point_stride"] == 12 and first["frame_id"] == "world"
    assert np.all(np.linalg.norm(points, axis=1) <= 100.0)  # in the sensor's frame: within the VLP-16's range


def test_a_3d_flights_paths_are_drawn_at_their_heights():
    from runtime.foxglove import FoxgloveDeriver

    d = FoxgloveDeriver()
    route = {"stamp": 1.0, "seq": 1, "goal": [4, 0, 6], "path": [[0, 0, 2], [2, 0, 4], [4, 0, 6]],
             "astar": [[0, 0, 2], [4, 0, 6]], "success": True, "reason": "reached"}
    out = {topic: msg for topic, _, msg in d.derive("agpf/uav0/plan/global", route, 0)}
    assert [p["position"]["z"] for p in out["foxglove/uav0/global_path"]["poses"]] == [2, 4, 6]
    plan = {"mode": "FOLLOW_GLOBAL", "local_path": [[0, 0], [1, 0]], "local_target": [1, 0], "height_m": [3.5, 4.0]}
    out = {topic: msg for topic, _, msg in d.derive("agpf/uav0/plan/local", plan, 0)}
    assert {p["position"]["z"] for p in out["foxglove/uav0/local_path"]["poses"]} == {3.5}


def test_the_geofence_is_drawn_as_outlines_valid_in_json_and_protobuf():
    from runtime.foxglove import FoxgloveDeriver
    from runtime.foxglove_protobuf import encode
    from tests.samples import SAMPLES

    fence = SAMPLES["agpf.Fence"]  # an inclusion polygon of 4 vertices and an exclusion circle
    d = FoxgloveDeriver()
    [(topic, name, update)] = d.derive("agpf/uav0/mission/fence", fence, 2_000_000_000)
    assert (topic, name) == ("foxglove/uav0/fence", "foxglove.SceneUpdate")
    assert (topic, name) in FoxgloveDeriver.topics("agpf/uav0/mission/fence")
    [entity] = update["entities"]
    lines = entity["lines"]
    assert len(lines) == 4 and all(line["type"] == 1 for line in lines)  # each area at the ground and the altitude
    assert [len(line["points"]) for line in lines] == [4, 4, 48, 48]
    circle = np.array([[p["x"], p["y"]] for p in lines[2]["points"]])
    assert np.allclose(np.hypot(*(circle - [10, 2]).T), 1.5)
    if SCHEMA_DIR is not None:
        official_validator("foxglove.SceneUpdate").validate(update)
    assert len(encode("foxglove.SceneUpdate", update)) > 0


def test_a_worlds_terrain_is_drawn_as_its_boxes_valid_in_json_and_protobuf():
    from runtime.foxglove import FoxgloveDeriver
    from runtime.foxglove_protobuf import encode
    from shared.world.model import is_terrain, load_world, world_document

    doc = world_document("valley")
    [(_, _, update)] = FoxgloveDeriver().derive("agpf/uav0/world/known", {"world": doc}, 0)
    terrain = next(e for e in update["entities"] if e["id"] == "terrain")
    boxes = [o for o in load_world("valley").obstacles if is_terrain(o)]
    assert len(terrain["cubes"]) == len(boxes)
    top = max(c["pose"]["position"]["z"] + c["size"]["z"] / 2 for c in terrain["cubes"])
    assert top == max(o.z_range[1] for o in boxes)  # the ridge's crest, 4.25 m
    if SCHEMA_DIR is not None:
        official_validator("foxglove.SceneUpdate").validate(update)
    assert len(encode("foxglove.SceneUpdate", update)) > 0
