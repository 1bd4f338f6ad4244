"""The observed map: static returns in 3 scans make a cell, a beam through it after its last return unmakes it,
and changes leave once, as a batch."""

import numpy as np

from services.planner_local.observed import ObservedMap
from shared.planning.grid import Grid


class Seen:
    """A FreeSpace stand-in: when each cell was last seen free."""

    def __init__(self, shape):
        self.seen = np.full(shape, -np.inf)


def grid(n=50):
    z = np.zeros((n, n), dtype=bool)
    return Grid(origin=np.zeros(2), cell_m=0.1, occupied=z, inflated=z, inflate_m=0.5)


def test_a_cell_comes_on_after_three_scans_and_is_shared_once():
    obs = ObservedMap(grid(), confirm_scans=3)
    wall = np.array([[2.05, y] for y in np.arange(1.0, 2.0, 0.1)])
    for t in (0.1, 0.2):
        obs.update(t, wall)
        assert obs.take_changes() is None  # seen twice: not yet
    obs.update(0.3, wall)
    added, removed = obs.take_changes()
    assert len(added) == 10 and removed == [] and obs.version == 1
    assert [20, 10] in added and obs.on[10, 20]
    obs.update(0.4, wall)
    assert obs.take_changes() is None  # nothing new
    assert sorted(map(tuple, obs.cells())) == sorted(map(tuple, added))


def test_the_same_scan_counts_once_and_out_of_sight_is_not_gone():
    obs = ObservedMap(grid(), confirm_scans=3)
    p = np.array([[1.05, 1.05]])
    for _ in range(5):
        obs.update(0.1, p)  # one scan, given five times
    assert not obs.on.any()
    for t in (0.2, 0.3):
        obs.update(t, p)
    assert obs.on[10, 10]
    free = Seen(obs.on.shape)
    obs.update(50.0, np.zeros((0, 2)), free, around=np.array([4.0, 4.0]), radius_m=5.0)  # long unseen
    assert obs.on[10, 10]


def test_a_beam_through_a_cell_after_its_last_return_removes_it():
    obs = ObservedMap(grid(), confirm_scans=3)
    p = np.array([[1.05, 1.05], [3.05, 3.05]])
    for t in (0.1, 0.2, 0.3):
        obs.update(t, p)
    obs.take_changes()
    free = Seen(obs.on.shape)
    free.seen[10, 10] = 0.2  # seen free before its last return: stays
    free.seen[30, 30] = 0.5  # after it: the obstacle has gone
    obs.update(0.5, np.zeros((0, 2)), free, around=np.array([2.0, 2.0]), radius_m=5.0)
    added, removed = obs.take_changes()
    assert added == [] and removed == [[30, 30]]
    assert obs.on[10, 10] and not obs.on[30, 30]


def test_on_and_off_within_one_batch_is_no_change():
    obs = ObservedMap(grid(), confirm_scans=1)
    obs.update(0.1, np.array([[1.05, 1.05]]))
    free = Seen(obs.on.shape)
    free.seen[10, 10] = 0.2
    obs.update(0.2, np.zeros((0, 2)), free, around=np.array([1.0, 1.0]), radius_m=2.0)
    assert obs.take_changes() is None and obs.version == 0


def test_a_clock_restart_sends_the_whole_map_again_and_judges_a_hold_afresh():
    """Times kept from the old timeline would hold the next whole map and ROUTE_BLOCKED back by its length."""
    from services.planner_local.node import LocalNode
    from shared.world.model import load_world

    node = LocalNode(load_world("gate"))

    def state(t, seq):
        return {"stamp": t, "seq": seq, "position": [1.5, 4.0, 3.0], "velocity": [0, 0, 0], "armed": True,
                "mode": "OFFBOARD"}

    for k in range(5):
        assert node.on_state(state(100.0 + 0.1 * k, k)) is None
    node._observed_out(100.4)  # the whole map went out; the next one is due at 102.4
    node._held_since = node._blocked_asked = 100.0
    seq = 5
    while node.timeline.latest > 50.0:  # the clock starts again from 0 (refused until it is consistent)
        node.on_state(state(0.1 * seq, seq))
        seq += 1
    node.on_state(state(0.1 * seq, seq))
    assert node._held_since is None and node._blocked_asked is None
    assert [p["full"] for _, p in node._observed_out(0.1 * seq)] == [True]
