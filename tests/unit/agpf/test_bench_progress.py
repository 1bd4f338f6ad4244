"""A scenario bench's progress line: what a person waiting on a long run wants to know."""

from agpf.bench.core import _progress


def _row(seed, reached=True, collided=False, reason=""):
    return {"seed": seed, "reached": reached, "collided": collided, "reason": reason}


def test_the_progress_names_the_failed_seeds_and_the_time_left_and_no_baseline_not_run():
    rows = {"agpf": [_row(0), _row(1, False, False, "time limit 54 s"), _row(2, False, True, "collision"), _row(3)]}
    line = _progress(rows, 4, 20, 120.0)
    assert line.startswith("4/20 scenarios (2 min, ~8 min left)")
    assert "AGPF 2 reached, 1 collisions, failed seeds 1 (time limit), 2 (collision)" in line
    assert "APF" not in line.replace("AGPF", "")  # --no-baseline: no APF figures that were never flown
    rows["apf"] = [_row(0, False, True, "collision")] * 4
    assert line in _progress(rows, 4, 20, 120.0) and "APF 0 reached, 4 collisions" in _progress(rows, 4, 20, 120.0)
