"""Closed-loop trials (the inspector sees the MR drone) against the open loop on the same seeds."""

from __future__ import annotations

from sitl_fixtures.evaluation import EvaluationPlan, run_evaluation

# P1 over the three Table II scenes at 1.5 m and one Table III trial, angular MSL, base seed 0.
SMALL = dict(seed=0, msl_units=("deg",), participants=("P1",), shapes=(0,), sizes=("small",), surfaces=("wall",),
             distances_m=(1.5,), study_table2=False)


def test_closed_loop_is_deterministic_and_finds_what_the_open_loop_loses():
    closed = run_evaluation(EvaluationPlan(**SMALL))
    again = run_evaluation(EvaluationPlan(**SMALL))
    opened = run_evaluation(EvaluationPlan(**SMALL, closed_loop=False))
    assert closed.table2 == again.table2 and closed.table3 == again.table3

    found_closed = sum(t.defects_found for t in closed.table2["deg"])
    found_open = sum(t.defects_found for t in opened.table2["deg"])
    present = sum(t.defects_present for t in closed.table2["deg"])
    # documented (docs/evaluation.md): watching the drone, the inspector keeps tracing until it is
    # placed, so every Table II defect at 1.5 m is found; open loop a look can be lost, never gained
    assert found_closed == present == 6
    assert found_open <= found_closed
    assert all(t.closed_loop for t in closed.table2["deg"] + closed.table3["deg"])
    assert not any(t.closed_loop for t in opened.table2["deg"] + opened.table3["deg"])
    assert sum(t.false_estimates for t in closed.table2["deg"]) == 0
    # the ground-truth phases describe the session the inspector made with feedback
    for t in closed.table2["deg"]:
        assert 0.0 < t.true_inspecting_share < 1.0 and t.true_focusing_share + t.true_inspecting_share < 1.0
    assert [t.duration_s for t in closed.table2["deg"]] != [t.duration_s for t in opened.table2["deg"]]
