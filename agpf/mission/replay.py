"""Replay a recording (docs/design.md §6) into a planner, offline or live.

Offline (`replay_service`): no Zenoh, no wall clock. Every cycle a planner
recorded names the inputs it used (`inputs`: stamp and seq of each message)
and the `--set` items it ran with (`settings`), so the replay rebuilds the
planner from the recorded world (world/known), feeds each cycle exactly those
inputs in the recorded order of cycles, and compares every output with the
recorded one. A restarted service (its seq starts again at 0) replays as a
fresh planner. Live (`replay_live`): republish the recorded messages onto
Zenoh at their recorded timing, like `ros2 bag play`.
"""

from __future__ import annotations

import bisect
import json
import logging
import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from shared import messages as m
from runtime.bus import key_matches
from shared.errors import InputError
from shared.world.model import parse_world

log = logging.getLogger("agpf.replay")

FLOAT_TOL = 1e-9
# numbering, wall-clock timing and the settings' spelling are not outputs of the computation; nor is `expanded`,
# the cells a replan's search expanded: D* Lite's work depends on its history, replans that found the same route
# and were not published included (a replay rebuilds the search from the published ones); the route is compared
IGNORED_FIELDS = {"seq", "cycle_ms", "settings", "expanded"}
SERVICES = ("planner_local", "planner_global")


def node_class(service: str):
    """The pure node a service runs (its declared INPUTS and OUTPUTS are what replay feeds and compares)."""
    if service == "planner_local":
        from services.planner_local.node import LocalNode
        return LocalNode
    if service == "planner_global":
        from services.planner_global.node import GlobalNode
        return GlobalNode
    raise InputError("--service", f"expected one of {', '.join(SERVICES)}, got {service!r}")


def inputs_of(service: str, vid: str = "*") -> list[str]:
    """The keys a service subscribes to, from its node's declaration."""
    return [m.key(template, vid) for template in node_class(service).INPUTS]


@dataclass
class Message:
    key: str
    log_ns: int
    data: bytes
    msg: dict


def load_recording(path: str | Path) -> list[Message]:
    """The valid agpf/** messages of a recording (each against its schema), in receive (log time) order."""
    from runtime.mcap_io import is_mcap, read_messages

    path = Path(path)
    if not path.is_file():
        raise InputError("recording", f"{str(path)!r} is not a file")
    if not is_mcap(path):
        raise InputError("recording", f"{str(path)!r} is not an MCAP file (no MCAP magic at its start)")
    out, skipped = [], 0
    try:
        for topic, log_ns, _pub, data, _schema in read_messages(path):
            if not topic.startswith("agpf/"):
                continue  # derived channels (foxglove/...) are not inputs
            name = m.type_of_key(topic)
            try:  # what the services would have dropped is no input and no output
                msg = m.decode(name, data) if name else None
            except m.MessageError:
                msg = None
            if msg is None:
                skipped += 1
                continue
            out.append(Message(topic, log_ns, data, msg))
    except Exception as exc:  # not MCAP at all
        raise InputError("recording", f"{str(path)!r} is not a readable MCAP file: {exc}") from None
    if not out:
        raise InputError("recording", f"{str(path)!r} holds no agpf message")
    if skipped:
        log.warning("%s: %d messages that fail their schema (or have none) left out", path, skipped)
    out.sort(key=lambda r: r.log_ns)
    return out


def first_difference(recorded, replayed, where: str = "", tol: float = FLOAT_TOL):
    """(field, recorded, replayed) of the first difference, None when equal (floats within tol)."""
    if isinstance(recorded, dict) and isinstance(replayed, dict):
        for k in sorted(set(recorded) | set(replayed)):
            if k in IGNORED_FIELDS:
                continue
            if k not in recorded or k not in replayed:
                return (f"{where}.{k}" if where else k), recorded.get(k, "<absent>"), replayed.get(k, "<absent>")
            d = first_difference(recorded[k], replayed[k], f"{where}.{k}" if where else k, tol)
            if d:
                return d
        return None
    if isinstance(recorded, list) and isinstance(replayed, list):
        if len(recorded) != len(replayed):
            return f"{where} (length)", len(recorded), len(replayed)
        for i, (a, b) in enumerate(zip(recorded, replayed)):
            d = first_difference(a, b, f"{where}[{i}]", tol)
            if d:
                return d
        return None
    if isinstance(recorded, (int, float)) and isinstance(replayed, (int, float)) \
            and not isinstance(recorded, bool) and not isinstance(replayed, bool):
        return None if abs(recorded - replayed) <= tol else (where, recorded, replayed)
    return None if recorded == replayed else (where, recorded, replayed)


def _without_ignored(msg: dict) -> dict:
    return {k: v for k, v in msg.items() if k not in IGNORED_FIELDS}


@dataclass
class Comparison:
    key: str
    stamp: float
    seq: int | None
    recorded: dict
    replayed: dict | None  # None: the replay could not produce it (its inputs are not in the recording)
    log_ns: int = 0

    @cached_property
    def difference(self):
        """(field, recorded, replayed) of the first difference, None when equal; computed once. Equal
        messages (the usual case of a replay) are told by one C-level comparison before the walk."""
        if self.replayed is None:
            return "inputs", "in the recording", "missing"
        if _without_ignored(self.recorded) == _without_ignored(self.replayed):
            return None
        return first_difference(self.recorded, self.replayed)


@dataclass
class ReplayResult:
    service: str
    settings: list[str]
    overrides: list[str]
    inputs_used: int = 0
    comparisons: list[Comparison] = field(default_factory=list)
    segments: int = 0
    unanswered: int = 0  # goals the recorded planner_global never answered (sent before it was up)

    @property
    def differing(self) -> list[Comparison]:
        return [c for c in self.comparisons if c.difference is not None]

    def summary(self) -> dict:
        diff = self.differing
        by_key: dict[str, list[int]] = {}
        for c in self.comparisons:
            counts = by_key.setdefault(c.key, [0, 0])
            counts[0] += 1
            counts[1] += c.difference is not None
        out = {"service": self.service, "settings": self.settings, "overrides": self.overrides,
               "instances": self.segments, "inputs_replayed": self.inputs_used,
               "outputs_compared": len(self.comparisons), "outputs_differing": len(diff),
               "by_key": {k: {"compared": a, "differing": b} for k, (a, b) in by_key.items()},
               "identical": not diff}
        if self.unanswered:
            out["goals_unanswered_in_recording"] = self.unanswered
        if diff:
            first = diff[0]
            fld, rec, rep = first.difference
            out["first_divergence"] = {"stamp": first.stamp, "key": first.key, "seq": first.seq, "field": fld,
                                       "recorded": _short(rec), "replayed": _short(rep)}
            out["effect"] = effect_of_change(self.comparisons)
        return out


def _short(value, limit: int = 160):
    text = json.dumps(value)
    return value if len(text) <= limit else text[:limit] + "…"


def world_of(messages: list[Message]):
    for r in messages:
        if r.key.endswith("/world/known"):
            return parse_world(r.msg["world"], "world/known")
    raise InputError("recording", "holds no world/known message: the world of the flight is unknown")


def _index(messages: list[Message], suffix: str) -> dict[tuple, dict]:
    return {(r.msg.get("stamp"), r.msg.get("seq")): r.msg for r in messages if r.key.endswith(suffix)}


def _segments(records: list[Message]) -> list[list[Message]]:
    """A publisher's messages split where its seq starts again (the service was restarted)."""
    out: list[list[Message]] = []
    last = None
    for r in records:
        seq = r.msg.get("seq", 0)
        if last is None or seq <= last:
            out.append([])
        out[-1].append(r)
        last = seq
    return out


def replay_service(messages: list[Message], service: str = "planner_local", overrides: list[str] | None = None,
                   vid: str | None = None) -> ReplayResult:
    """Replay one service of a recording offline and compare every output (see the module docstring)."""
    from services.settings import parse_tree

    if service not in SERVICES:
        raise InputError("--service", f"must be one of {', '.join(SERVICES)}, got {service!r}")
    parse_tree(overrides).require_read([service], f"a replay of {service}")
    vid = vid or _vid_of(messages)
    world = world_of(messages)
    if world.vehicles and vid not in world.vids:
        raise InputError("--vid", f"{vid!r} is not a vehicle of the recording's world ({', '.join(world.vids)})")
    world = world.for_vehicle(vid)
    if service == "planner_local":
        return _replay_local(messages, world, vid, list(overrides or []))
    return _replay_global(messages, world, vid, list(overrides or []))


def vids_of(messages: list[Message]) -> list[str]:
    """The vehicles whose planner_local plans a recording holds, in the world's order (a fleet: several)."""
    planned = {r.key.split("/")[1] for r in messages if r.key.endswith("/plan/local")}
    try:
        order = world_of(messages).vids
    except InputError:
        order = []
    return [v for v in order if v in planned] + sorted(planned - set(order))


def _vid_of(messages: list[Message]) -> str:
    for r in messages:
        parts = r.key.split("/")
        if len(parts) > 2 and parts[1] != "sim":
            return parts[1]
    raise InputError("recording", "holds no vehicle's messages")


# a recording made before the one settings tree names its settings the old way: bare names were the planner's own
LEGACY_COMPONENT = {"planner_local": "local", "planner_global": "global"}


def _merge(settings: list[str], overrides: list[str], service: str) -> list[str]:
    """The settings a replayed node runs with: the recorded ones, then the user's `--set` items (which win)."""
    from services.settings import parse_tree

    own = LEGACY_COMPONENT[service]
    recorded = [item if "." in item.partition("=")[0] else f"{own}.{item}" for item in settings]
    return parse_tree(recorded + overrides).read_by(service)


def _replay_local(messages, world, vid, overrides) -> ReplayResult:
    from services.planner_local.node import EVENT, PLAN, SETPOINT, TRACKS, LocalNode, safe_setpoint

    plans = [r for r in messages if r.key == m.key(PLAN, vid)]
    if not plans:
        raise InputError("recording", f"holds no {m.key(PLAN, vid)} message: nothing of planner_local to replay")
    if "inputs" not in plans[0].msg:
        raise InputError("recording", "its plan/local messages do not name their inputs "
                                      "(recorded before replay support): it cannot be replayed exactly")
    feeds = [(name, m.key(template, vid), handler) for template, (name, handler) in LocalNode.INPUTS.items()]
    index = {key: _index(messages, key) for _, key, _ in feeds}
    setpoint_segments = _segments([r for r in messages if r.key == m.key(SETPOINT, vid)])
    event_segments = _segments([r for r in messages if r.key == m.key(EVENT, vid)
                                and r.msg.get("source") == "planner_local"])
    # the tracks of the scans (and a 3-D LiDAR's clouds) that recorded cycles took (a recording cut after a
    # cycle's tracks, before its plan, holds tracks no replayed cycle makes)
    perceived = {("scan", r["stamp"], r["seq"]) for p in plans for r in p.msg.get("inputs", {}).get("perceived", [])}
    perceived |= {("cloud", r["stamp"], r["seq"]) for p in plans for r in p.msg.get("inputs", {}).get("clouds", [])}
    tracks_segments = _segments([r for r in messages if r.key == m.key(TRACKS, vid) and _tracks_of(r.msg) in perceived])
    peer_index: dict[str, dict] = {}  # a fleet's: the other vehicles' states, by vid, as the cycles name them
    own_states = sorted((r.msg for r in messages if r.key == m.key("agpf/{vid}/vehicle/state", vid)),
                        key=lambda s: s["stamp"])
    own_stamps = [s["stamp"] for s in own_states]

    def state_at(t: float) -> dict:
        """The vehicle's newest recorded state stamped <= t (where a hold setpoint holds it)."""
        return own_states[max(bisect.bisect_right(own_stamps, t + 1e-9) - 1, 0)]

    # the cycle's vehicle state goes in first: live, the states stream in at 30 Hz, so the vehicle's clock stood at
    # the cycle when its scans came; fed after them, a scan more than FUTURE_S past the previous cycle's state was
    # refused as "ahead of the vehicle's clock" (cycles 1.1 s apart at start-up, on a busy machine)
    state_feeds = [f for f in feeds if f[0] == "state"]
    other_feeds = [f for f in feeds if f[0] != "state"]
    used: set = set()

    def feed(key: str, table: dict, r: dict, handler) -> bool:
        """Hand the node the recorded message a reference names; False when the recording lacks it."""
        msg = table.get((r["stamp"], r["seq"]))
        if msg is None:
            return False
        used.add((key, r["stamp"], r["seq"]))
        handler(msg)
        return True

    recorded_settings = plans[0].msg.get("settings", [])
    result = ReplayResult("planner_local", recorded_settings, overrides)
    known = None
    plans_by_segment = _segments(plans)
    for n, segment in enumerate(plans_by_segment):
        settings = _merge(segment[0].msg.get("settings", []), overrides, "planner_local")
        node = LocalNode(world, settings, known)
        known = node.known  # the known map does not depend on the local planner's settings
        cycles: list[tuple[float, object, object]] = []
        events: list[dict] = []
        tracks: list[dict] = []
        scan_key = m.key("agpf/{vid}/sensor/scan", vid)
        cloud_key = m.key("agpf/{vid}/sensor/cloud", vid)
        for rec in segment:
            refs = rec.msg.get("inputs")
            missing = refs is None
            refs = refs or {}
            fed = True
            for name, suffix, handler in state_feeds:  # the cycle's vehicle state first (state_feeds' comment)
                if refs.get(name) is not None:
                    fed &= feed(suffix, index[suffix], refs[name], getattr(node, handler))
            for r in refs.get("perceived", []):  # every scan perception took in the cycle, in order
                fed &= feed(scan_key, index[scan_key], r, node.on_scan)
            for r in refs.get("clouds", []):  # and every cloud (a 3-D LiDAR's), in order
                fed &= feed(cloud_key, index[cloud_key], r, node.on_cloud)
            node.peers.clear()  # exactly the other vehicles' states the cycle used (a fleet), none fed before
            for r in refs.get("peers", []):
                key = m.key("agpf/{vid}/vehicle/state", r["vid"])
                if key not in peer_index:
                    peer_index[key] = _index([x for x in messages if x.key == key], key)
                fed &= feed(key, peer_index[key], r, lambda msg, peer=r["vid"]: node.on_peer_state(peer, msg))
            if "scan" in refs and refs["scan"] is None:  # the cycle had no scan: neither has the replay's
                node.forget_scans()
            for name, suffix, handler in other_feeds:
                if refs.get(name) is not None:
                    fed &= feed(suffix, index[suffix], refs[name], getattr(node, handler))
            missing = missing or not fed
            if missing or not node.ready(rec.msg["stamp"]):
                result.comparisons.append(Comparison(_suffix(PLAN), rec.msg["stamp"], rec.msg.get("seq"), rec.msg,
                                                     None, rec.log_ns))
                continue
            out = node.cycle(rec.msg["stamp"])
            node.after_plan(rec.msg["stamp"])  # as live, after the cycle: a 3-D flight's next cycles read the map
            cycles.append((rec.msg["stamp"], node.plan, node.fence))
            plan = next(payload for key, payload in out if key == PLAN)
            result.comparisons.append(Comparison(_suffix(PLAN), rec.msg["stamp"], rec.msg.get("seq"), rec.msg,
                                                 plan, rec.log_ns))
            events += [(payload, rec.log_ns) for key, payload in out if key == EVENT]
            tracks += [(payload, rec.log_ns) for key, payload in out if key == TRACKS]
        # a recording that ends (cut, or damaged: it is read up to the damage) after its last cycle's plan and before
        # that cycle's events were written: those events are not in it, and are no difference
        recorded_events = event_segments[n] if n < len(event_segments) else []
        at_end = n == len(plans_by_segment) - 1
        while at_end and len(events) > len(recorded_events) and events[-1][0]["stamp"] == segment[-1].msg["stamp"]:
            events.pop()
        for rec, payload, log_ns in _pair(event_segments, n, events):
            result.comparisons.append(Comparison(_suffix(EVENT), rec.msg["stamp"], rec.msg.get("seq"), rec.msg,
                                                 payload, log_ns))
        by_input = {_tracks_of(p): (p, log_ns) for p, log_ns in tracks}
        for rec in (tracks_segments[n] if n < len(tracks_segments) else []):  # paired by the scan or cloud of
            payload, log_ns = by_input.get(_tracks_of(rec.msg), (None, rec.log_ns))
            result.comparisons.append(Comparison(_suffix(TRACKS), rec.msg["stamp"], rec.msg.get("seq"), rec.msg,
                                                 payload, log_ns))
        stamps = [c[0] for c in cycles]
        for rec in (setpoint_segments[n] if n < len(setpoint_segments) else []):
            t = rec.msg["stamp"]
            i = int(np.searchsorted(stamps, t + 1e-12, side="right")) - 1
            payload = None
            if i >= 0:  # as the node makes it, the hold where the vehicle is included (its state at t)
                payload, _ = safe_setpoint(cycles[i][1], t, world, state_at(t), cycles[i][2])
            result.comparisons.append(Comparison(_suffix(SETPOINT), t, rec.msg.get("seq"), rec.msg, payload,
                                                 rec.log_ns))
        result.segments += 1
    result.inputs_used = len(used)
    result.comparisons.sort(key=lambda c: (c.stamp, c.log_ns))
    return result


def _tracks_of(msg: dict):
    """What a perception/tracks message is of: ("scan" or "cloud", stamp, seq), or None."""
    for kind in ("scan", "cloud"):
        r = msg.get("inputs", {}).get(kind) or {}
        if r.get("stamp") is not None:
            return kind, r["stamp"], r.get("seq")
    return None


def _pair(recorded_segments, n, replayed):
    """(recorded, replayed, log time) of one instance's messages, in order; a missing partner is an empty payload.
    `replayed` holds (payload, log time of the cycle that made it); the log time is the replayed message's own,
    so that a file written from the replay keeps its events in their cycles' order."""
    recorded = recorded_segments[n] if n < len(recorded_segments) else []
    for i in range(max(len(recorded), len(replayed))):
        payload, log_ns = replayed[i] if i < len(replayed) else ({}, None)
        if i < len(recorded):
            yield recorded[i], payload, recorded[i].log_ns if log_ns is None else log_ns
        else:  # the replay produced an event the recording does not have
            yield Message("event", log_ns, b"", {"stamp": payload["stamp"], "seq": None}), payload, log_ns


def _replay_global(messages, world, vid, overrides) -> ReplayResult:
    from services.planner_global.node import EVENT, PATH, GlobalNode

    base = f"agpf/{vid}/"
    paths = [r for r in messages if r.key == m.key(PATH, vid)]
    rejections = [r for r in messages if r.key == m.key(EVENT, vid) and r.msg.get("kind") == "GOAL_REJECTED"
                  and isinstance(r.msg.get("detail", {}).get("inputs"), dict)]
    answers = paths + rejections
    if not answers:
        raise InputError("recording", "holds no answer of planner_global (plan/global, GOAL_REJECTED)")
    if "inputs" not in (paths[0].msg if paths else rejections[0].msg["detail"]):
        raise InputError("recording", "its plan/global messages do not name their inputs "
                                      "(recorded before replay support): it cannot be replayed exactly")
    states = _index(messages, base + "vehicle/state")  # this vehicle's (a fleet's share stamps and seqs)
    goals = _index(messages, base + "mission/goal")  # (stamp, seq) -> goal
    observed = [r.msg for r in messages if r.key == base + "world/observed"]  # in the order they came
    voxels = [r.msg for r in messages if r.key == base + "world/voxels"]  # a 3-D flight replans on them
    fences = _index(messages, base + "mission/fence")  # (stamp, seq) -> the autopilot's geofence
    settings = (paths[0].msg if paths else {}).get("settings", [])
    result = ReplayResult("planner_global", settings, overrides)
    nodes: dict[tuple, list] = {}  # settings -> [GlobalNode, observed messages fed, voxel messages fed]
    replayed: dict[tuple, dict] = {}  # (settings, goal ref, state ref, observed ref, trigger) -> the replayed answer
    for rec in answers:
        inputs = (rec.msg.get("inputs") if rec.key == m.key(PATH, vid) else rec.msg["detail"]["inputs"]) or {}
        rec_settings = tuple(_merge(rec.msg.get("settings", settings), overrides, "planner_global"))
        goal_ref, state_ref, observed_ref = inputs.get("goal"), inputs.get("state"), inputs.get("observed")
        trigger = rec.msg.get("trigger")
        voxels_ref, fence_ref = inputs.get("voxels"), inputs.get("fence")
        ident = (rec_settings, _ref_key(goal_ref), _ref_key(state_ref), _ref_key(observed_ref), _ref_key(voxels_ref),
                 _ref_key(fence_ref), trigger)
        if ident not in replayed:
            goal = goals.get(_ref_key(goal_ref)) if goal_ref else None
            state = states.get(_ref_key(state_ref)) if state_ref else None
            if goal is None or (state_ref and state is None):
                replayed[ident] = None
            else:
                entry = nodes.get(rec_settings) or nodes.setdefault(rec_settings,
                                                                    [GlobalNode(world, list(rec_settings)), 0, 0])
                node = entry[0]
                if observed_ref is not None:  # the observed map as it stood: its messages fed in their order
                    while entry[1] < len(observed) \
                            and (observed[entry[1]]["stamp"], observed[entry[1]]["seq"]) <= _ref_key(observed_ref):
                        node.on_observed(observed[entry[1]])
                        entry[1] += 1
                        result.inputs_used += 1
                if voxels_ref is not None:  # and the voxel map's (a 3-D flight)
                    while entry[2] < len(voxels) \
                            and (voxels[entry[2]]["stamp"], voxels[entry[2]]["seq"]) <= _ref_key(voxels_ref):
                        node.on_voxels(voxels[entry[2]])
                        entry[2] += 1
                        result.inputs_used += 1
                fence = fences.get(_ref_key(fence_ref)) if fence_ref else None
                if fence is not None:  # the geofence the plan was made within
                    node.on_fence(fence)
                    result.inputs_used += 1
                node.state = state
                # the clock when the goal came is an input like the others: the answer's stamp is not checked
                node.t = rec.msg["stamp"]
                if trigger is None:
                    answer = node.on_goal(goal)
                else:
                    node.goal_msg = goal
                    answer = node.replan_now(trigger)
                answer = [payload for template, payload in answer if m.key(template, vid) == rec.key
                          and payload.get("kind") == rec.msg.get("kind")]
                replayed[ident] = answer[0] if answer else None
                result.inputs_used += 1 + (state is not None)
        payload = replayed[ident]
        if payload is not None:
            payload = {**payload, "stamp": rec.msg["stamp"]}  # a republish repeats the plan at its own stamp
        result.comparisons.append(Comparison(rec.key[len(base):], rec.msg["stamp"], rec.msg.get("seq"), rec.msg,
                                             payload, rec.log_ns))
    answered = {ident[1] for ident in replayed}
    result.unanswered = sum(k not in answered for k in goals)
    result.segments = len(_segments(paths)) if paths else 1
    result.comparisons.sort(key=lambda c: (c.stamp, c.log_ns))
    return result


def _suffix(template: str) -> str:
    """How a replay names an output: its key after agpf/<vid>/ (plan/local, cmd/setpoint, event, ...)."""
    return template.split("/", 2)[2]


def _ref_key(r: dict | None):
    return None if r is None else (r["stamp"], r["seq"])


def effect_of_change(comparisons: list[Comparison]) -> dict:
    """What the replayed planner did differently: the spans where its mode differs, the largest path change."""
    spans, worst, worst_sp = [], (0.0, None), (0.0, None)
    for c in comparisons:
        if not c.replayed:
            continue
        if c.key == "plan/local":
            rec_mode, rep_mode = c.recorded.get("mode"), c.replayed.get("mode")
            if rec_mode != rep_mode:
                if spans and spans[-1]["recorded"] == rec_mode and spans[-1]["replayed"] == rep_mode \
                        and spans[-1]["open"]:
                    spans[-1]["to_s"], spans[-1]["cycles"] = c.stamp, spans[-1]["cycles"] + 1
                else:
                    spans.append({"from_s": c.stamp, "to_s": c.stamp, "recorded": rec_mode, "replayed": rep_mode,
                                  "cycles": 1, "open": True})
            elif spans:
                spans[-1]["open"] = False
            d = path_deviation(c.recorded.get("local_path", []), c.replayed.get("local_path", []))
            if d > worst[0] and math.isfinite(d):  # (a path against none is in the mode spans)
                worst = (d, c.stamp)
        elif c.key == "plan/global":
            d = path_deviation(c.recorded.get("path", []), c.replayed.get("path", []))
            if d > worst[0] and math.isfinite(d):
                worst = (d, c.stamp)
        elif c.key == "cmd/setpoint":
            d = float(np.linalg.norm(np.subtract(c.recorded["position"], c.replayed["position"])))
            if d > worst_sp[0]:
                worst_sp = (d, c.stamp)
    for s in spans:
        s.pop("open")
    return {"mode_spans": spans, "largest_path_deviation_m": worst[0], "at_s": worst[1],
            "largest_setpoint_deviation_m": worst_sp[0], "setpoint_at_s": worst_sp[1]}


def path_deviation(a, b) -> float:
    """Symmetric Hausdorff distance between two polylines' vertices (m); inf when only one is empty."""
    a, b = np.asarray(a, dtype=float).reshape(-1, 2), np.asarray(b, dtype=float).reshape(-1, 2)
    if len(a) == 0 or len(b) == 0:
        return 0.0 if len(a) == len(b) else math.inf
    from scipy.spatial import cKDTree

    return float(max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()))


def format_report(s: dict) -> str:
    """The replay summary as a person reads it (agpf replay prints it on stderr)."""
    lines = []
    out = lines.append
    out(f"{s['service']}: {s['instances']} instance(s), {s['inputs_replayed']} input messages replayed, "
        f"{s['outputs_compared']} outputs compared, {s['outputs_differing']} differ"
        + (f" (settings changed: {' '.join(s['overrides'])})" if s["overrides"] else ""))
    for k, c in s["by_key"].items():
        out(f"  {k:14s} {c['compared']:6d} compared {c['differing']:6d} differ")
    if s["identical"]:
        out("identical to the recording")
        return "\n".join(lines)
    d = s["first_divergence"]
    out(f"first divergence at t = {d['stamp']:.3f} s on {d['key']} (seq {d['seq']}), field {d['field']}:\n"
        f"  recorded {json.dumps(d['recorded'])}\n  replayed {json.dumps(d['replayed'])}")
    e = s["effect"]
    if e["mode_spans"]:
        out("  from_s    to_s  cycles  recorded mode    replayed mode")
        for span in e["mode_spans"][:20]:
            out(f"  {span['from_s']:6.2f}  {span['to_s']:6.2f}  {span['cycles']:6d}  {span['recorded']:15s}  "
                f"{span['replayed']}")
        if len(e["mode_spans"]) > 20:
            out(f"  … {len(e['mode_spans']) - 20} more spans")
    out(f"largest path deviation {e['largest_path_deviation_m']:.3f} m"
        + (f" at t = {e['at_s']:.2f} s" if e["at_s"] is not None else "")
        + f"; largest setpoint deviation {e['largest_setpoint_deviation_m']:.3f} m")
    return "\n".join(lines)


def write_replayed(messages: list[Message], result: ReplayResult, out: str | Path, foxglove: bool = True,
                   world: dict | None = None) -> int:
    """A new recording: the recorded inputs with the replayed outputs in place of the recorded ones."""
    from runtime.mcap_io import Recording

    vid = _vid_of(messages)
    replaced = {(f"agpf/{vid}/{c.key}", c.recorded.get("stamp"), c.recorded.get("seq"))
                for c in result.comparisons}
    rows = [(r.log_ns, r.key, r.data) for r in messages
            if (r.key, r.msg.get("stamp"), r.msg.get("seq")) not in replaced]
    last_seq: dict[str, int] = {}
    for c in sorted(result.comparisons, key=lambda c: c.log_ns):
        key = f"agpf/{vid}/{c.key}"
        seq = c.recorded.get("seq")
        if seq is None:  # an output the recording does not have: numbered on from the one before (a seq that
            seq = last_seq.get(key, -1) + 1  # went back would read as a restarted service)
        last_seq[key] = seq
        if c.replayed:
            rows.append((c.log_ns, key, m.encode(m.type_of_key(key), {**c.replayed, "seq": seq})))
    rows.sort(key=lambda row: row[0])
    rec = Recording(out, foxglove=foxglove, world=world)
    try:
        for log_ns, key, data in rows:
            rec.add(key, data, log_time_ns=log_ns)
    finally:
        rec.finish()
    return rec.count


MAX_STEP_S = 5.0  # agpf replay --live: the longest pause between two stamps it waits through


def replay_live(messages: list[Message], bus, rate: float = 1.0, keys: list[str] = ("agpf/**",), progress=None,
                stop=None) -> int:
    """Republish the recorded messages matching any of `keys`, in recorded order, at the flight's own timing (its
    sim clock: the newest stamp so far) divided by `rate`.

    Not at log time: `agpf up --rate 5` recorded at 5 x real time, and a recorder that fell behind logged a second
    of states within a millisecond; a planner fed such a burst takes only its newest state (a slow node skips
    ticks) and plans on other ticks than the recorded ones. A stamp jumping ahead (a pause) waits at most
    MAX_STEP_S."""
    chosen = [r for r in messages if any(key_matches(k, r.key) for k in keys)]
    if not chosen:
        raise InputError("--keys", f"no recorded message matches {' '.join(keys)!r}")
    t0 = time.monotonic()
    clock, due = None, t0  # the flight's sim time so far; when the current message is due
    last_report = t0
    for n, r in enumerate(chosen, 1):
        stamp = (r.msg or {}).get("stamp")
        if isinstance(stamp, (int, float)) and (clock is None or stamp > clock):
            due += 0.0 if clock is None else min(stamp - clock, MAX_STEP_S) / rate
            clock = stamp
        wait = due - time.monotonic()
        if wait > 0:
            if stop is not None and stop.wait(wait):
                return n - 1
            elif stop is None:
                time.sleep(wait)
        bus.put_raw(r.key, r.data)
        if progress and time.monotonic() - last_report >= 2.0:
            last_report = time.monotonic()
            progress(n, len(chosen), clock if clock is not None else 0.0)
    return len(chosen)
