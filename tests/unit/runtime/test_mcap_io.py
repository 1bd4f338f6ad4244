"""Recordings: the CDR channels decode from their own ros2msg definitions by a decoder that is not ours."""

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from runtime.mcap_io import Recording, read_messages
from shared import messages as m
from tests.samples import SAMPLES


def test_cdr_channels_decode_with_the_ros2_decoder_foxglove_uses(tmp_path):
    """mcap-ros2-support reads a scan and an observed map from nothing but the file: its schema says all."""
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "cdr.mcap"
    rec = Recording(path)
    scan = {**SAMPLES["agpf.Scan"], "ranges": [None, 2.5, 4.75]}
    rec.add("agpf/uav0/sensor/scan", m.encode("agpf.Scan", scan), log_time_ns=5)
    rec.add("agpf/uav0/world/observed", m.encode("agpf.ObservedMap", SAMPLES["agpf.ObservedMap"]), log_time_ns=6)
    rec.add("agpf/uav0/event", m.encode("agpf.Event", SAMPLES["agpf.Event"]), log_time_ns=7)
    rec.add("agpf/uav0/sensor/cloud", m.encode("agpf.PointCloud", SAMPLES["agpf.PointCloud"]), log_time_ns=8)
    rec.finish()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = {channel.topic: (schema, channel, msg) for schema, channel, _, msg in
                   reader.iter_decoded_messages(topics=["agpf/uav0/sensor/scan", "agpf/uav0/world/observed",
                                                        "agpf/uav0/sensor/cloud"])}
    schema, channel, got = decoded["agpf/uav0/sensor/scan"]
    assert (channel.message_encoding, schema.encoding, schema.name) == ("cdr", "ros2msg", "agpf/msg/Scan")
    assert got.stamp == scan["stamp"] and got.seq == scan["seq"] and list(got.position) == scan["position"]
    assert got.angle_increment_rad == pytest.approx(scan["angle_increment_rad"])
    assert np.isinf(got.ranges[0]) and list(got.ranges[1:]) == [2.5, 4.75]
    _, _, obs = decoded["agpf/uav0/world/observed"]
    want = SAMPLES["agpf.ObservedMap"]
    assert list(obs.added) == [c for cell in want["added"] for c in cell] and obs.full is False
    assert list(obs.shape) == want["shape"] and obs.version == want["version"]
    schema, _, cloud = decoded["agpf/uav0/sensor/cloud"]
    assert schema.name == "agpf/msg/PointCloud"
    assert np.allclose(np.reshape(cloud.points, (-1, 3)), SAMPLES["agpf.PointCloud"]["points"])
    # the JSON channel stays JSON, and publish time is each message's stamp whatever its encoding
    rows = {topic: (pub, data) for topic, _, pub, data, _ in read_messages(path)}
    assert json.loads(rows["agpf/uav0/event"][1])["kind"] == SAMPLES["agpf.Event"]["kind"]
    assert rows["agpf/uav0/sensor/scan"][0] == int(scan["stamp"] * 1e9)


def test_a_key_sent_in_both_encodings_keeps_each_message_decodable(tmp_path):
    path = tmp_path / "both.mcap"
    rec = Recording(path)
    rec.add("agpf/uav0/sensor/scan", m.encode("agpf.Scan", SAMPLES["agpf.Scan"]), log_time_ns=1)
    rec.add("agpf/uav0/sensor/scan", json.dumps({**SAMPLES["agpf.Scan"], "seq": 21}).encode(), log_time_ns=2)
    rec.finish()
    with open(path, "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
    assert sorted(c.message_encoding for c in channels) == ["cdr", "json"]
    seqs = [m.decode("agpf.Scan", data)["seq"] for _, _, _, data, _ in read_messages(path)]
    assert seqs == [SAMPLES["agpf.Scan"]["seq"], 21]
