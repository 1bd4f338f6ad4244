"""Test data shared by several test files: a valid message of each type, ways to break one, the golden
recordings."""

import json
import math

from hypothesis import strategies as st

from shared.messages import KEYS
from tests.harness import ROOT

# every key a mission with the planar LiDAR (the default) sends: all but the 3-D LiDAR's cloud and voxel map, and
# the geofence (only an autopilot with a fence plan has one)
PLANAR_KEYS = [k for k in KEYS if k not in ("agpf/{vid}/sensor/cloud", "agpf/{vid}/world/voxels",
                                            "agpf/{vid}/mission/fence")]

SAMPLES = {
    "agpf.Clock": {"stamp": 1.5, "seq": 3, "rate": 10.0},
    "agpf.Truth": {"stamp": 0.0, "seq": 0, "obstacles": [{"id": "d1", "position": [1, 2, 3], "velocity": [0, -1, 0]}]},
    "agpf.Goal": {"stamp": 0.0, "seq": 1, "position": [10, 10]},
    "agpf.Fence": {"stamp": 2.0, "seq": 1, "source": "vehicle_sim", "version": 1, "areas": [
        {"kind": "inclusion", "polygon": [[0, 0], [20, 0], [20, 12], [0, 12]]},
        {"kind": "exclusion", "center": [10, 2], "radius_m": 1.5}]},
    "agpf.KnownWorld": {"stamp": 0.0, "seq": 0, "world": {"name": "map1"}},
    "agpf.GlobalPath": {"stamp": 0.1, "seq": 0, "goal": [10, 10], "path": [[0, 0], [10, 10]], "astar": [[0, 0]],
                        "success": True, "reason": "reached", "length_m": 14.1},
    "agpf.LocalPlan": {"stamp": 2.0, "seq": 20, "mode": "AVOID_STATIC", "scenario": 2, "case": 3,
                       "local_target": [4, 4], "local_astar": [[0, 0], [0.1, 0.1]], "local_path": [[0, 0], [0.5, 0.5]],
                       "u_do": None, "reason": "max_steps"},
    "agpf.Setpoint": {"stamp": 2.0, "seq": 100, "position": [1, 2, 3], "velocity": [1, 0, 0], "acceleration": None,
                      "yaw_rad": None, "mode": "FOLLOW_GLOBAL"},
    "agpf.VehicleState": {"stamp": 2.0, "seq": 60, "position": [1, 2, 3], "velocity": [0, 0, 0], "roll_rad": 0.0,
                          "pitch_rad": 0.0, "yaw_rad": 0.0, "armed": True, "mode": "OFFBOARD", "landed": False},
    "agpf.Scan": {"stamp": 2.0, "seq": 20, "position": [0, 0, 3], "yaw_rad": 0.0, "angle_min_rad": -math.pi,
                  "angle_increment_rad": math.pi / 180, "range_max_m": 5.0, "ranges": [None, 2.5, 4.9]},
    "agpf.PointCloud": {"stamp": 2.0, "seq": 20, "position": [0, 0, 3], "yaw_rad": 0.5, "range_max_m": 100.0,
                        "points": [[1.0, 2.0, 0.25], [3.5, -1.0, -0.5]]},
    "agpf.VoxelMap": {"stamp": 2.0, "seq": 3, "origin": [-1, -1, 0], "cell_m": 0.2, "shape": [60, 60, 35],
                      "version": 2, "full": False, "added": [[30, 40, 10], [31, 40, 10]], "removed": [[5, 6, 7]]},
    "agpf.Tracks": {"stamp": 2.0, "seq": 20, "tracks": [{"id": "d1", "position": [3, 3], "velocity": [-1, 0],
                                                         "radius_m": 0.4}]},
    "agpf.Event": {"stamp": 9.0, "seq": 2, "source": "planner_local", "kind": "GOAL_REACHED", "detail": {}},
    "agpf.ObservedMap": {"stamp": 2.0, "seq": 3, "origin": [-1, -1], "cell_m": 0.1, "shape": [120, 120],
                         "version": 2, "full": False, "added": [[30, 40], [31, 40]], "removed": [[5, 6]]},
}



json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner, max_size=5),
    max_leaves=30)


def mutations(sample: dict):
    """A valid message with one field dropped, retyped, made non-finite, or blown up."""
    keys = sorted(sample)
    return st.one_of(
        st.sampled_from(keys).map(lambda k: {kk: v for kk, v in sample.items() if kk != k}),
        st.tuples(st.sampled_from(keys), json_values).map(lambda kv: {**sample, kv[0]: kv[1]}),
        st.sampled_from(keys).map(lambda k: {**sample, k: [1.0] * 200_001}),
        st.sampled_from(keys).map(lambda k: {**sample, k: float("nan")}),
        st.sampled_from(keys).map(lambda k: {**sample, k: float("inf")}),
    )


def as_bytes(payload) -> bytes:
    return json.dumps(payload, allow_nan=True).encode()  # NaN and Infinity as a careless sender writes them



DATA = ROOT / "tests" / "data"
GOLDEN = {"map3": DATA / "golden_map3.mcap", "dyn1": DATA / "golden_dyn1.mcap"}


