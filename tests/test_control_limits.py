"""Safety: integrated joint targets never leave [q_min, q_max], whatever the target and start.

10^4 closed-loop steps (20 hypothesis examples x 5 targets x 100 steps) with
quadprog, plus a shorter run with cvxpy. The check is exact: no tolerance.
"""
import math

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from umirobot_edu import QPController, UMIRobot

ROBOT = UMIRobot()
QUADPROG = QPController(ROBOT)

finite = dict(allow_nan=False, allow_infinity=False)
# slightly outside the limits too, as a real arm's reading can be
start = st.lists(st.floats(-math.pi / 2 - 0.05, math.pi / 2 + 0.05, **finite), min_size=5, max_size=5)
# reachable, unreachable, far away, behind the base, under the floor
translation = st.lists(st.floats(-2.0, 2.0, **finite), min_size=3, max_size=3)
rotation = st.lists(st.floats(-1.0, 1.0, **finite), min_size=4, max_size=4).filter(
    lambda r: sum(x * x for x in r) > 1e-6
)
targets = st.lists(st.tuples(translation, rotation), min_size=5, max_size=5)
SETTINGS = dict(deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow])


def run_and_check(ctrl, q0, targets, steps_each):
    q = np.array(q0)
    q_min, q_max = ROBOT.q_min, ROBOT.q_max
    for k, (t_d, r_d) in enumerate(targets):
        for _ in range(steps_each):
            q = q + ctrl.step(q, t_d, r_d) * ctrl.sampling_time
            assert np.all(q >= q_min) and np.all(q <= q_max), f"left the limits: q = {q.tolist()}"


@settings(max_examples=20, **SETTINGS)
@given(start, targets)
def test_quadprog_never_leaves_the_limits(q0, targets):
    run_and_check(QUADPROG, q0, targets, steps_each=100)


def test_quadprog_never_leaves_the_limits_far_targets_pin_the_joints():
    # a target 10 m away drives joints onto their limits and keeps them there
    q = np.zeros(5)
    for k in range(2000):
        q = q + QUADPROG.step(q, [10.0 * math.cos(k / 300), 10.0 * math.sin(k / 300), -10.0],
                              [0.0, 1.0, 0.0, 0.0]) * QUADPROG.sampling_time
        assert np.all(q >= ROBOT.q_min) and np.all(q <= ROBOT.q_max)
    assert np.isclose(np.abs(q), math.pi / 2, atol=1e-6).any(), "some joint should sit on a limit"


def test_cvxpy_never_leaves_the_limits():
    ctrl = QPController(ROBOT, solver="cvxpy")
    rng = np.random.default_rng(11)
    q0 = rng.uniform(-math.pi / 2 - 0.05, math.pi / 2 + 0.05, 5)
    tg = [(rng.uniform(-2, 2, 3), rng.normal(size=4)) for _ in range(4)]
    run_and_check(ctrl, q0, tg, steps_each=50)
