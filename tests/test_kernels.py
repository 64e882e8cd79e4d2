"""The tick's arithmetic against a recorded reference (tests/data/tick_reference.json.gz, made by
tests/data/make_tick_reference.py from a closed loop with sensor noise, a push and two walking steps): a rewrite
of the arithmetic (compiled kernels, fewer model calls) must give the same numbers. A change of the equations
themselves records it again.

The stored samples replayed into a new controller must give the estimator's outputs and the QP problems to
1e-10 (they depend on the samples only), and the QP's answers to the solver's tolerance (they also depend on
the warm start)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from wbc_push.robot import load_robot

DATA = Path(__file__).parent / "data"
ESTIMATOR_KEYS = ("est_q", "est_v", "foot_wrenches", "zmp_measured", "cog", "grf", "com_acceleration")
EXACT = {"rtol": 1e-10, "atol": 1e-10}


def _reference_module():
    spec = importlib.util.spec_from_file_location("make_tick_reference", DATA / "make_tick_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def reference():
    ref = _reference_module()
    return ref, ref.load_reference()


@pytest.fixture(scope="module")
def alone(reference):
    ref, data = reference
    return ref.replay_estimator(data, load_robot("g1"), ref.tasks_of_reference())


@pytest.fixture(scope="module")
def replayed(reference):
    ref, data = reference
    stacked, problems = ref.replay(ref.states_of(data), load_robot("g1"), ref.tasks_of_reference(),
                                   float(data["period"]))
    return ref, data, stacked, problems


def test_the_reference_covers_double_and_single_support(replayed):
    _, data, _, _ = replayed
    feet = data["qp_stance"].sum(axis=1)
    assert (feet == 2).sum() > 50 and (feet == 1).sum() > 50


@pytest.mark.parametrize("key", ESTIMATOR_KEYS)
def test_estimator_outputs_match_the_reference(replayed, key):
    _, data, stacked, _ = replayed
    np.testing.assert_allclose(stacked[key], data[key], **EXACT)


def test_contacts_match_the_reference(replayed):
    _, data, stacked, _ = replayed
    np.testing.assert_array_equal(stacked["est_stance"], data["est_stance"])
    np.testing.assert_array_equal(stacked["qp_stance"], data["qp_stance"])


def test_the_estimator_alone_covers_drops_tilts_slides_and_single_support(reference):
    ref, data = reference
    ticks = data["alone_tick"]
    assert len(ticks) == len(data["t"]) - len(ref.DROPPED) and np.diff(ticks).max() > 2   # samples dropped
    assert (data["alone_stance"].sum(axis=1) == 1).sum() > 50 and data["est_in_lifting"].any()
    moved = np.isin(ticks, list(ref.MOVED))
    # each moved anchor was found off the legs' sole-to-sole vector and re-anchored within the tick
    assert np.all(np.abs(data["alone_anchors"][moved, 0, 1] - data["alone_anchors"][np.flatnonzero(moved) - 1, 0, 1])
                  < 0.5 * min(abs(d) for d in ref.MOVED.values()))


@pytest.mark.parametrize("field", [f for f in _reference_module().ALONE_FIELDS if f not in ("stance", "settled")])
def test_the_estimator_alone_matches_the_reference(reference, alone, field):
    _, data = reference
    np.testing.assert_allclose(alone[f"alone_{field}"], data[f"alone_{field}"], **EXACT)


def test_the_estimator_alone_has_the_reference_contacts(reference, alone):
    _, data = reference
    for field in ("stance", "settled", "tick"):
        np.testing.assert_array_equal(alone[f"alone_{field}"], data[f"alone_{field}"])


def test_qp_problems_match_the_reference(replayed):
    ref, data, _, problems = replayed
    assert sorted(problems) == list(ref.PROBLEM_TICKS)
    for tick, problem in problems.items():
        for field in ref.PROBLEM_FIELDS:
            stored = data[f"problem{tick}_{field}"]
            np.testing.assert_allclose(problem[field], stored, **EXACT, err_msg=f"tick {tick}: {field}")


def test_qp_answers_match_the_reference_to_the_solver_tolerance(replayed):
    _, data, stacked, _ = replayed
    for key in ("qp_acceleration", "qp_tau", "command"):
        np.testing.assert_allclose(stacked[key], data[key], rtol=1e-5, atol=1e-5, err_msg=key)
