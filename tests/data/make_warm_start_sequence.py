"""Records `warm_start_sequence.json.gz` for tests/test_wbc.py: the whole-body QP's inputs (configuration,
velocity, references) tick by tick after a walking capture step, where warm-started ProxQP solves failed.

The trial is the demo's walking push (6 steps, pushed from the front at 0.3 m/s in the middle of the left
single support, no sensor noise). The capture step lands on both feet: a new stance, so the solver starts
afresh there, and from that tick until the tick after the last retry every tick's inputs are stored.
Replayed into a new `WholeBodyQP`, they give the problems of the closed loop in the same order, and the
same retries (checked here before writing).

    .venv/bin/python tests/data/make_warm_start_sequence.py
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np

from wbc_push.references import ComReference, MomentumReference, SwingReference, WholeBodyReferences
from wbc_push.robot import RobotSpec, load_robot
from wbc_push.taskfile import TaskConfig, load_tasks
from wbc_push.wbc.qp import WbcSolution, WholeBodyQP
from wbc_push.wbc.terms import compute_model_terms

OUT = Path(__file__).with_name("warm_start_sequence.json.gz")   # JSON floats round-trip exactly
FEET = ("left", "right")


def _row(info) -> dict[str, np.ndarray]:
    est, ref = info.estimate, info.references
    swing = ref.swing
    return {
        "q": est.q, "v": est.v,
        "com": np.array([ref.com.position, ref.com.velocity, ref.com.acceleration]),
        "com_feedback": np.array(ref.com_feedback),
        "stance": np.array([f in ref.stance for f in FEET]),
        "swing_foot": np.array(-1 if swing is None else FEET.index(swing.foot)),
        "swing": np.zeros((3, 3)) if swing is None else np.array([swing.position, swing.velocity,
                                                                   swing.acceleration]),
        "swing_rotation": np.eye(3) if swing is None else swing.rotation,
        "torso": ref.torso, "pelvis": ref.pelvis,
        "momentum": np.array([ref.momentum.target, ref.momentum.rate]),
        "momentum_weight": np.array(ref.momentum.weight),
        "zmp_rate": np.full(2, np.nan) if ref.zmp_rate is None else ref.zmp_rate, "zmp": ref.zmp,
    }


def save(data: dict[str, np.ndarray], path: Path = OUT) -> None:
    """The arrays as gzipped JSON: per key its dtype, shape and values."""
    text = json.dumps({k: {"dtype": v.dtype.str, "shape": list(v.shape), "values": v.ravel().tolist()}
                       for k, v in data.items()})
    with gzip.open(path, "wt", encoding="utf-8") as f:
        f.write(text)


def load(path: Path = OUT) -> dict[str, np.ndarray]:
    """The arrays `save` wrote."""
    with gzip.open(path, "rt", encoding="utf-8") as f:
        raw = json.load(f)
    return {k: np.array(v["values"], dtype=v["dtype"]).reshape(v["shape"]) for k, v in raw.items()}


def references(data: dict[str, np.ndarray], k: int) -> WholeBodyReferences:
    """Tick k's references from the stored arrays."""
    swing = None
    if data["swing_foot"][k] >= 0:
        swing = SwingReference(FEET[int(data["swing_foot"][k])], *data["swing"][k], data["swing_rotation"][k])
    zmp_rate = None if np.isnan(data["zmp_rate"][k]).any() else data["zmp_rate"][k]
    return WholeBodyReferences(ComReference(*data["com"][k]), tuple(data["com_feedback"][k]),
                               tuple(f for f, on in zip(FEET, data["stance"][k], strict=True) if on), swing,
                               data["torso"][k], data["pelvis"][k],
                               MomentumReference(*data["momentum"][k], float(data["momentum_weight"][k])),
                               zmp_rate, data["zmp"][k])


def terms(data: dict[str, np.ndarray], k: int, robot: RobotSpec, qp: WholeBodyQP):
    """Tick k's model terms from the stored configuration and velocity."""
    return compute_model_terms(robot.model, None, data["q"][k], data["v"][k], qp.contact_frames,
                               qp.orientation_frames)


def replay(data: dict[str, np.ndarray], robot: RobotSpec, tasks: TaskConfig
           ) -> tuple[WholeBodyQP, list[WbcSolution], list[int]]:
    """The stored ticks through a new `WholeBodyQP`: the QP, each tick's solution and the solver's retries
    after each tick."""
    qp = WholeBodyQP(robot, tasks.wbc)
    solutions, retries = [], []
    for k in range(len(data["q"])):
        solutions.append(qp.solve(terms(data, k, robot, qp), references(data, k)))
        retries.append(qp.solver.retries)
    return qp, solutions, retries


def record(robot: RobotSpec, tasks: TaskConfig) -> dict[str, np.ndarray]:
    from wbc_push.analysis.reproduce import push_phase
    from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec

    rows: list[dict[str, np.ndarray]] = []
    retries: list[int] = []

    def on_tick(sim) -> None:
        controller = run.controller
        info = controller.last_info
        if info is not None and controller.locomotion.capture_steps:
            rows.append(_row(info))
            retries.append(controller.qp.solver.retries)

    push = PushRequest("pelvis", 180.0, 0.3, 0.1)
    run = TrialRun(TrialSpec(gait="walk", steps=6, phase=push_phase(tasks, 0.5), push=push), robot, tasks,
                   metrics=False, on_tick=on_tick)
    run.run_until(3.9)
    assert run.controller.stats.qp_failures == 0 and not run.fell
    stance = np.array([row["stance"] for row in rows])
    landing = next(k for k in range(1, len(rows)) if (stance[k] != stance[k - 1]).any())
    counts = np.array(retries[landing:]) - retries[landing - 1]
    assert counts[0] == 0 and counts[-1] > 0, "no retry after the landing"
    end = int(np.flatnonzero(np.diff(counts))[-1]) + 2    # the tick after the last retry
    data = {key: np.array([row[key] for row in rows[landing:landing + end]]) for key in rows[0]}
    data["retries"] = counts[:end]
    return data


if __name__ == "__main__":
    g1, default = load_robot("g1"), load_tasks("default")
    arrays = record(g1, default)
    _, solutions, replayed = replay(arrays, g1, default)
    assert all(s.ok for s in solutions)
    assert replayed == arrays["retries"].tolist(), (replayed, arrays["retries"].tolist())
    save(arrays)
    print(f"{OUT}: {len(arrays['q'])} ticks, {arrays['retries'][-1]} retries, {OUT.stat().st_size} bytes")
