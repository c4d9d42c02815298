"""Safety: integrated joint targets never leave [q_min, q_max], whatever the target and start.

10^4 closed-loop steps (20 hypothesis examples x 5 targets x 100 steps) with
quadprog, plus a shorter run with cvxpy. The check is exact: no tolerance.
From a start inside the limits ``q + u T`` itself stays inside (any gain
``k <= 1/T``). A reading outside them is driven back at rate ``k``: with the
discrete-time bound ``k = 1/T`` in one step, with the paper's ``k = 1`` (the
default) gradually, and ``integrate``'s clip keeps the target inside meanwhile.
"""
import math

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from umirobot_edu import QPController, UMIRobot

from umirobot_edu.control import integrate

ROBOT = UMIRobot()
QUADPROG = QPController(ROBOT)                                        # the paper's rows, k = 1
ONE_STEP = QPController(ROBOT, limit_gain=1 / QUADPROG.sampling_time)  # the discrete-time bound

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
    inside = bool(ROBOT.within_limits(q))
    for k, (t_d, r_d) in enumerate(targets):
        for _ in range(steps_each):
            u = ctrl.step(q, t_d, r_d)
            if not inside:  # a reading outside: every joint outside is driven back, the clip keeps the target in
                assert np.all(u[q > q_max] < 0) and np.all(u[q < q_min] > 0)
                q = integrate(q, u, ctrl.sampling_time, q_min, q_max)
                inside = True
                continue
            q = q + u * ctrl.sampling_time
            assert np.all(q >= q_min) and np.all(q <= q_max), f"left the limits: q = {q.tolist()}"


@settings(max_examples=20, **SETTINGS)
@given(start, targets)
def test_quadprog_never_leaves_the_limits(q0, targets):
    run_and_check(QUADPROG, q0, targets, steps_each=100)


@settings(max_examples=8, **SETTINGS)
@given(start, targets)
def test_the_discrete_time_bound_brings_a_reading_back_in_one_step(q0, targets):
    q = np.array(q0)
    q_next = q + ONE_STEP.step(q, *targets[0]) * ONE_STEP.sampling_time   # no clip
    assert np.all(q_next >= ROBOT.q_min) and np.all(q_next <= ROBOT.q_max)
    run_and_check(ONE_STEP, q_next, targets, steps_each=40)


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
