"""`agpf replay`: golden recordings replay exactly into today's planners, a changed coefficient is caught and
explained, replayed outputs can be written out, bad recordings fail with one line, and a live replay drives a
separately started planner_local to the recorded outputs.

The golden files are a few seconds of `agpf up` on map3 and dyn1 (`make golden` refreshes them, on purpose)."""

import itertools
import json
import math
import subprocess
import sys
import time

import pytest

from agpf.mission import replay as rp
from tests.harness import ROOT, free_port, run_cli
from tests.samples import GOLDEN

@pytest.mark.parametrize("world", sorted(GOLDEN))
@pytest.mark.parametrize("service", ["planner_local", "planner_global"])
def test_golden_recordings_replay_identically(world, service):
    code, summary, err = run_cli("replay", GOLDEN[world], "--check", "--service", service)
    assert code == 0, err[-2000:]
    assert summary["identical"] and summary["outputs_differing"] == 0
    assert summary["inputs_replayed"] > 0 and summary["outputs_compared"] > 0
    if service == "planner_local":
        assert {"plan/local", "cmd/setpoint", "event"} <= set(summary["by_key"])
        assert summary["by_key"]["plan/local"]["compared"] >= 80  # >= 8 s of cycles at 10 Hz
    assert "identical to the recording" in err


def test_golden_dyn1_covers_the_dynamic_avoidance():
    modes = {m.msg["mode"] for m in rp.load_recording(GOLDEN["dyn1"]) if m.key.endswith("/plan/local")}
    assert "AVOID_DYNAMIC" in modes
    modes = {m.msg["mode"] for m in rp.load_recording(GOLDEN["map3"]) if m.key.endswith("/plan/local")}
    assert "AVOID_STATIC" in modes


def test_a_changed_coefficient_is_reported_as_a_divergence():
    code, summary, err = run_cli("replay", GOLDEN["map3"], "--check", "--set", "local.K_O=3")
    assert code == 1
    assert not summary["identical"] and summary["outputs_differing"] > 0
    first = summary["first_divergence"]
    assert first["key"] in {"plan/local", "cmd/setpoint", "event"} and first["field"]
    assert first["recorded"] != first["replayed"]
    assert summary["overrides"] == ["local.K_O=3"]
    assert summary["effect"]["largest_path_deviation_m"] > 0.01
    assert "first divergence at t =" in err and "largest path deviation" in err


def test_a_changed_mode_decision_shows_in_the_mode_table():
    # every track slower than 5 m/s counts as a static obstacle: dyn1's sphere (1 m/s) is avoided as a static one
    code, summary, err = run_cli("replay", GOLDEN["dyn1"], "--check", "--set", "local.dyn_min_speed_mps=5")
    assert code == 1
    spans = summary["effect"]["mode_spans"]
    assert spans and all(s["recorded"] != s["replayed"] for s in spans)
    assert any(s["recorded"] == "AVOID_DYNAMIC" and s["replayed"] == "AVOID_STATIC" and s["cycles"] >= 5
               for s in spans)
    assert summary["by_key"]["event"]["differing"] > 0  # the MODE events differ too
    assert "recorded mode" in err


def test_a_changed_global_coefficient_is_caught_too():
    code, summary, _ = run_cli("replay", GOLDEN["map3"], "--check", "--service", "planner_global", "--set", "global.K_A=5")
    assert code == 1
    assert summary["by_key"]["plan/global"]["differing"] == summary["by_key"]["plan/global"]["compared"] > 0


def test_replayed_outputs_written_out_replay_identically(tmp_path):
    out = tmp_path / "k_o_3.mcap"
    code, summary, _ = run_cli("replay", GOLDEN["map3"], "--check", "--set", "local.K_O=3", "--out", out)
    assert code == 1 and summary["written"] > 0
    # the new file holds the recorded inputs and the K_O=3 outputs, which name their settings: it replays exactly
    code, again, err = run_cli("replay", out, "--check")
    assert code == 0, err[-2000:]
    assert again["outputs_compared"] == summary["outputs_compared"]
    plans = [m.msg for m in rp.load_recording(out) if m.key.endswith("/plan/local")]
    assert plans and all(p["settings"] == ["local.K_O=3"] for p in plans)


def test_first_difference_compares_floats_within_1e9():
    a = {"stamp": 1.0, "seq": 3, "mode": "HOLD", "local_path": [[0.0, 1.0], [2.0, 3.0]], "cycle_ms": 1.0}
    assert rp.first_difference(a, {**a, "seq": 9, "cycle_ms": 7.0}) is None  # numbering and timing are not outputs
    assert rp.first_difference(a, {**a, "local_path": [[0.0, 1.0], [2.0, 3.0 + 5e-10]]}) is None
    assert rp.first_difference(a, {**a, "local_path": [[0.0, 1.0], [2.0, 3.0 + 2e-9]]}) == \
        ("local_path[1][1]", 3.0, 3.0 + 2e-9)
    assert rp.first_difference(a, {**a, "local_path": [[0.0, 1.0]]}) == ("local_path (length)", 2, 1)
    assert rp.first_difference(a, {**a, "mode": "RETURN"}) == ("mode", "HOLD", "RETURN")
    b = dict(a)
    del b["mode"]
    assert rp.first_difference(a, b) == ("mode", "HOLD", "<absent>")


def test_bad_recordings_fail_with_one_line(tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file\n")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(GOLDEN["map3"].read_bytes()[:300])
    for path, words in ((tmp_path / "missing.mcap", "is not a file"), (text, "MCAP"), (cut, "no agpf message")):
        code, result, err = run_cli("replay", path, "--check")
        assert code == 2, (path, err)
        assert words in result["error"] and "Traceback" not in err
    code, result, err = run_cli("replay", GOLDEN["map3"], "--check", "--service", "sensor_sim")
    assert code == 2 and "--service" in result["error"]
    code, result, err = run_cli("replay", GOLDEN["map3"], "--check", "--set", "local.no_such_coefficient=1")
    assert code == 2 and "no_such_coefficient" in result["error"] and "Traceback" not in err
    code, result, err = run_cli("replay", GOLDEN["map3"], "--check", "--live")
    assert code == 2 and "--check" in result["error"]
    code, result, err = run_cli("replay", GOLDEN["map3"], "--set", "local.K_O=3")  # without --check: a report
    assert code == 0 and result["outputs_differing"] > 0


def test_a_recording_without_inputs_is_refused(tmp_path):
    from runtime.mcap_io import Recording

    out = tmp_path / "old.mcap"
    rec = Recording(out)
    for m in rp.load_recording(GOLDEN["map3"]):
        data = m.data
        if m.key.endswith("/plan/local"):
            msg = dict(m.msg)
            msg.pop("inputs")
            data = json.dumps(msg).encode()
        rec.add(m.key, data, log_time_ns=m.log_ns)
    rec.finish()
    code, result, _ = run_cli("replay", out, "--check")
    assert code == 2 and "inputs" in result["error"]


@pytest.mark.slow  # a real multi-process mission (or one on wall-clock timing): make test-heavy
@pytest.mark.serial
def test_live_replay_drives_a_separate_planner_to_the_recorded_outputs():
    """`agpf replay --live --inputs-of planner_local` into a planner_local process started on its own."""
    from runtime.bus import ZenohBus, zenoh_config

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = ZenohBus(zenoh_config("router", listen=[endpoint]))
    watcher = ZenohBus(zenoh_config("client", connect=[endpoint]))
    live = []
    watcher.subscribe("agpf/uav0/plan/local", lambda key, msg: live.append(msg))
    planner = subprocess.Popen([sys.executable, "-m", "services.planner_local", "--world", "map3", "--connect",
                                endpoint], stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 60
        while "agpf/uav0/health/planner_local" not in watcher.alive("agpf/uav0/health/*"):
            assert time.monotonic() < end and planner.poll() is None, "planner_local did not come up"
            time.sleep(0.1)
        code, result, err = run_cli("replay", GOLDEN["map3"], "--live", "--inputs-of", "planner_local",
                                    "--connect", endpoint)
        assert code == 0, err[-2000:]
        time.sleep(0.5)
    finally:
        planner.terminate()
        planner.wait(timeout=10)
        watcher.close()
        router.close()
    recorded = {m.msg["stamp"]: m.msg for m in rp.load_recording(GOLDEN["map3"]) if m.key.endswith("/plan/local")}
    assert result["published"] > 500 and not any(k.endswith("plan/local") for k in result["keys"])
    replayed = {msg["stamp"]: msg for msg in live}
    common = sorted(set(recorded) & set(replayed))
    assert len(common) >= 0.9 * len(recorded), (len(common), len(recorded))
    same_inputs = [t for t in common if recorded[t]["inputs"] == replayed[t]["inputs"]]
    identical = [t for t in same_inputs if rp.first_difference(recorded[t], replayed[t]) is None]
    same_mode = [t for t in common if recorded[t]["mode"] == replayed[t]["mode"]]
    assert len(same_inputs) >= 0.9 * len(common), (len(same_inputs), len(common))
    # a cycle continues from the last plan (its setpoint is the next one's reference and start speed): while every
    # cycle has run on the inputs recorded the outputs are identical; after one arrived otherwise (live timing),
    # later cycles with the same inputs differ by what that left behind: the same modes, paths within 0.3 m
    # (from the first cycle both planned; the recorded planner began late, at 2.368, and its start-up ticks fell off the
    # 10 Hz grid, 2.636 and 3.568, where the replayed planner planned at 2.6 and 3.5: the cycles after still match)
    first_other = next((t for t in sorted(recorded) if t > common[0] and t not in same_inputs), math.inf)  # or missed
    before = [t for t in same_inputs if t < first_other]
    assert all(t in identical for t in before), [t for t in before if t not in identical][:5]
    matching_start = list(itertools.takewhile(lambda t: t in identical, same_inputs))
    assert len(matching_start) >= 8, (matching_start, [t for t in same_inputs if t not in identical][:5])
    assert len(same_mode) >= 0.95 * len(common)
    # (a cycle whose inputs differ, say a global path that came sooner than to the recorded planner, may differ more)
    worst = max(rp.path_deviation(recorded[t]["local_path"], replayed[t]["local_path"]) for t in same_inputs)
    assert worst < 0.3, worst


def test_a_corrupt_message_in_a_recording_is_left_out_and_named(tmp_path):
    """A scan that fails its schema cannot be replayed: the cycles that used it are reported, nothing crashes."""
    from runtime.mcap_io import Recording

    out = tmp_path / "corrupt.mcap"
    rec = Recording(out)
    broken = None
    for m in rp.load_recording(GOLDEN["map3"]):
        data = m.data
        if broken is None and m.key.endswith("/sensor/scan") and m.msg["stamp"] > 8.0:
            broken, data = m.msg["stamp"], data[: len(data) // 2]  # cut in half: not JSON any more
        rec.add(m.key, data, log_time_ns=m.log_ns)
    rec.finish()
    code, summary, err = run_cli("replay", out, "--check")
    assert code == 1 and "Traceback" not in err
    assert "fail their schema" in err
    first = summary["first_divergence"]
    # first: perception's tracks of the broken scan (stamped with it), or the cycle that would have used it
    assert first["field"] == "inputs" and first["replayed"] == "missing" and first["stamp"] >= broken


def test_a_recording_made_before_cdr_replays_the_same(tmp_path):
    """Recordings from before the bulk types moved to CDR hold scans and maps as JSON: they load and replay."""
    from runtime.mcap_io import Recording
    from shared import messages

    out = tmp_path / "json_scans.mcap"
    rec = Recording(out)
    converted = 0
    for m in rp.load_recording(GOLDEN["map3"]):
        name = messages.type_of_key(m.key)
        data = m.data
        if name in messages.CDR_TYPES:
            data, converted = messages.encode_json_parsed(name, m.msg)[0], converted + 1
            assert data.startswith(b"{")
        rec.add(m.key, data, log_time_ns=m.log_ns)
    rec.finish()
    assert converted > 50
    for service in ("planner_local", "planner_global"):
        code, summary, err = run_cli("replay", out, "--check", "--service", service)
        assert code == 0, err


def test_a_slow_start_replays_exactly():
    """agpf up on a busy machine (make test, seen 2 in ~8 runs): the first two cycles 1.1 s apart, the second took
    three scans. Fed after those scans, its state came too late: the newest scan was refused as ahead of the
    vehicle's clock (FUTURE_S past the previous state). tests/data/slow_start_map3.mcap is that flight's first 3 s."""
    code, summary, err = run_cli("replay", ROOT / "tests" / "data" / "slow_start_map3.mcap", "--check")
    assert code == 0, err[-1500:]
    assert summary["identical"] and summary["by_key"]["plan/local"]["compared"] > 10


def test_live_replay_keeps_the_flights_timing_not_the_recorders():
    """Messages the recorder logged in one burst go out as far apart as their stamps (divided by the rate); a
    pause in the stamps is waited through for at most MAX_STEP_S; the recorded order is kept."""

    class Clocked:
        def __init__(self):
            self.sent = []

        def put_raw(self, key, data):
            self.sent.append((time.monotonic(), key))

    burst = [rp.Message(f"agpf/uav0/vehicle/state#{i}", 1_000_000, b"", {"stamp": s})
             for i, s in enumerate([1.0, 1.1, 1.2, 1.2, 1.0, 1000.0])]  # all logged at once; an old stamp; a pause
    bus = Clocked()
    assert rp.replay_live(burst, bus, rate=20.0, keys=["agpf/**"]) == 6
    times = [t for t, _ in bus.sent]
    assert [k for _, k in bus.sent] == [m.key for m in burst]
    since = [t - times[0] for t in times]  # each message is due at its stamp's offset from the first (/ rate)
    # never early; the schedule is absolute, so after a late message the next wait is shorter (gaps may be)
    assert since[1] >= 0.1 / 20 - 1e-4 and since[2] >= 0.2 / 20 - 1e-4
    assert times[-1] - times[0] >= (0.2 + rp.MAX_STEP_S) / 20 - 1e-4
