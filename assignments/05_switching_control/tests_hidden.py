"""Hidden tests of assignment 05 (run by the grader, never shipped to students).

The closed loop is simulated here: the student's process only computes u for
each q the grader sends; the pose is evaluated by the reference process.
"""
import numpy as np

from umirobot_edu.instructor.grading.checks import as_array, expect, expect_close, finite_difference, fmt

LIMIT = np.pi / 2


def _unit(rng):
    r = rng.normal(size=4)
    return r / np.linalg.norm(r)


def _hprod(a, b):
    w = a[0] * b[0] - a[1:] @ b[1:]
    return np.concatenate([[w], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])])


def _conj(h):
    return h * np.array([1.0, -1, -1, -1])


def test_translation_error(student, ref, rng):
    for _ in range(5):
        t, td = rng.normal(size=3), rng.normal(size=3)
        expect_close(student.translation_error(t, td), np.concatenate([[0.0], t - td]),
                     call=f"translation_error({fmt(t)}, {fmt(td)})")


def test_switching_error_matches_reference(student, ref, rng):
    for _ in range(10):
        r, rd = _unit(rng), _unit(rng)
        expect_close(student.switching_rotation_error(r, rd), ref.switching_rotation_error(r, rd),
                     call=f"switching_rotation_error({fmt(r)}, {fmt(rd)})", atol=1e-12)


def test_switching_error_picks_the_smaller(student, ref, rng):
    for _ in range(10):
        r, rd = _unit(rng), _unit(rng)
        x = _hprod(_conj(r), rd)
        call = f"switching_rotation_error({fmt(r)}, {fmt(rd)})"
        e = as_array(student.switching_rotation_error(r, rd), call, (4,))
        smaller = min(np.linalg.norm(x - [1, 0, 0, 0]), np.linalg.norm(x + [1, 0, 0, 0]))
        expect(abs(np.linalg.norm(e) - smaller) < 1e-9, f"{call} has norm {np.linalg.norm(e):.6g}; the smaller "
               f"candidate has norm {smaller:.6g}")
        expect_close(student.switching_rotation_error(-r, rd), -e, atol=1e-12,
                     call=f"switching_rotation_error(-r, rd) == -switching_rotation_error(r, rd) for r={fmt(r)}")
        expect_close(student.switching_rotation_error(rd, rd), np.zeros(4), atol=1e-12,
                     call=f"switching_rotation_error(rd, rd) for rd={fmt(rd)}")
        expect_close(student.switching_rotation_error(-rd, rd), np.zeros(4), atol=1e-12,
                     call=f"switching_rotation_error(-rd, rd) for rd={fmt(rd)} (the same rotation)")


def test_hamilton_minus(student, ref, rng):
    for _ in range(5):
        a, b = rng.normal(size=4), rng.normal(size=4)
        H = as_array(student.hamilton_minus(b), f"hamilton_minus({fmt(b)})", (4, 4))
        expect_close(H @ a, _hprod(a, b), call=f"hamilton_minus({fmt(b)}) @ {fmt(a)} == a b")


def test_rotation_error_jacobian(student, ref, rng):
    for _ in range(3):
        q, rd = rng.uniform(-LIMIT, LIMIT, size=5), _unit(rng)
        _, _, _, Jr = ref.pose_and_jacobians(q)
        call = f"rotation_error_jacobian(Jr at q={fmt(q)}, {fmt(rd)})"
        Je = expect_close(student.rotation_error_jacobian(Jr, rd), ref.rotation_error_jacobian(Jr, rd),
                          call=call, atol=1e-12)
        fd = finite_difference(lambda x: _hprod(_conj(ref.pose_and_jacobians(x)[1]), rd), q)
        expect_close(Je, fd, atol=1e-6, call=f"{call} vs finite differences of r(q)* rd")


def _helper_values(student, t, td, r, rd, Jr):
    """The student's helpers at this state, or None if any raises or has the wrong shape."""
    try:
        e_t = as_array(student.translation_error(t, td), "translation_error", (4,))
        e_r = as_array(student.switching_rotation_error(r, rd), "switching_rotation_error", (4,))
        Je = as_array(student.rotation_error_jacobian(Jr, rd), "rotation_error_jacobian", (4, 5))
    except Exception:  # noqa: BLE001 - a helper that raises or times out: use the reference only
        return None
    if not (np.isfinite(e_t).all() and np.isfinite(e_r).all() and np.isfinite(Je).all()):
        return None
    return e_t, e_r, Je


def _wrong_helpers(student, ref, t, td, r, rd, Jr) -> list[str]:
    """Names of the student's helpers that differ from the reference at this state."""
    wrong = []
    for name, args in (("translation_error", (t, td)), ("switching_rotation_error", (r, rd)),
                       ("rotation_error_jacobian", (Jr, rd))):
        try:
            ok = np.allclose(getattr(student, name)(*args), getattr(ref, name)(*args), atol=1e-9)
        except Exception:  # noqa: BLE001 - any failure of a helper counts as wrong
            ok = False
        if not ok:
            wrong.append(name)
    return wrong


def _helper_note(wrong: list[str]) -> str:
    if not wrong:
        return ""
    return (f" Note: your {', '.join(wrong)} differ{'s' if len(wrong) == 1 else ''} from the reference at this "
            f"state (see {'its' if len(wrong) == 1 else 'their'} own test); pinv_control uses "
            f"{'it' if len(wrong) == 1 else 'them'}, so fix {'it' if len(wrong) == 1 else 'them'} first.")


def test_pinv_control_matches_reference(student, ref, rng):
    # eta varies: a controller that ignores it must fail. pinv_control is compared with u built from the
    # reference's helpers, and also accepted when it is -eta pinv(J) e built from the student's own helpers
    # (so that one slip in a helper costs points in that helper's test, not here too).
    for _ in range(5):
        q, q_goal = rng.uniform(-1.2, 1.2, size=5), rng.uniform(-1.2, 1.2, size=5)
        eta = float(rng.choice([0.5, 1.5, 2.5, 7.0]) * rng.uniform(0.9, 1.1))
        td, rd, _, _ = ref.pose_and_jacobians(q_goal)
        t, r, Jt, Jr = ref.pose_and_jacobians(q)
        call = f"pinv_control({fmt(q)}, {fmt(td)}, {fmt(rd)}, {eta:.6g})"
        want = ref.pinv_control(q, td, rd, eta)
        got = as_array(student.pinv_control(q, td, rd, eta), call, (5,))
        if np.allclose(got, want, atol=1e-8, rtol=1e-6):
            continue
        own = _helper_values(student, t, td, r, rd, Jr)
        if own is not None:
            e = np.concatenate([own[0], own[1]])
            u_own = -eta * np.linalg.pinv(np.vstack([Jt, own[2]])) @ e
            # a degenerate composition (e.g. helpers returning zeros) proves nothing: not accepted
            if np.linalg.norm(u_own) > 1e-9 and np.allclose(got, u_own, atol=1e-8, rtol=1e-6):
                continue
        wrong = _wrong_helpers(student, ref, t, td, r, rd, Jr)
        expect(False, f"{call} returned {fmt(got)}, expected {fmt(want)} (u = -eta pinv(J) e with this eta)."
               + _helper_note(wrong))


def test_pinv_control_converges(student, ref, rng):
    for trial in range(2):
        q_goal = rng.uniform(-1.0, 1.0, size=5)
        eta = float(rng.uniform(3.0, 6.0))
        td, rd, _, _ = ref.pose_and_jacobians(q_goal)
        q0 = q_goal + rng.uniform(-0.15, 0.15, size=5)
        q = q0.copy()
        for _ in range(150):
            q = q + 0.02 * as_array(student.pinv_control(q, td, rd, eta), f"pinv_control({fmt(q)}, ..., {eta:.6g})", (5,))
        t, r, _, _ = ref.pose_and_jacobians(q)
        err = min(np.linalg.norm(_hprod(_conj(r), rd) - [1, 0, 0, 0]), np.linalg.norm(_hprod(_conj(r), rd) + [1, 0, 0, 0]))
        if np.linalg.norm(t - td) < 1e-4 and err < 1e-4:
            continue
        t0, r0, _, Jr0 = ref.pose_and_jacobians(q0)
        expect(False, f"from q={fmt(q0)} toward the pose of q={fmt(q_goal)}, 150 steps of q += 0.02 u (eta = "
               f"{eta:.3g}) ended with translation error {np.linalg.norm(t - td):.3g} m and rotation error "
               f"{err:.3g} (expected < 1e-4)." + _helper_note(_wrong_helpers(student, ref, t0, td, r0, rd, Jr0)))
