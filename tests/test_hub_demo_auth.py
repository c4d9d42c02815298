"""The demo hub's sign-in without a hub: the admin has a password of its own (issue 23, item 6).

The admin (``instructor``) holds a token that opens every student's quiz
answers, so the students' shared password must not sign it in, nor the
admin's sign in a student. The config the demo writes is loaded here with a
plain traitlets config and the authenticator JupyterHub would load from it;
its ``authenticate`` and ``get_authenticated_user`` coroutines are called
directly, as the hub's login handler does.
"""
from __future__ import annotations

import asyncio
import json
import re
import stat
from importlib.metadata import entry_points
from pathlib import Path

import pytest
from traitlets.config import Config

from umirobot_edu.instructor.hub import demo
from umirobot_edu.instructor.hub.environment import StudentEnvironment


@pytest.fixture()
def configured(tmp_path):
    """The demo's settings and config written for alice and bob, and the authenticator they select."""
    env = StudentEnvironment(tmp_path / "env", "test")
    env.prefix.mkdir()
    (env.prefix / "pyvenv.cfg").write_text("home = /usr/bin\n")
    state = tmp_path / "state"
    students, admin = "students-pass-1234", demo.admin_password()
    demo.write_config(state, env, 8123, ("alice", "bob"), students, admin)
    c = Config()
    demo.configure_demo(c, str(state / demo.SETTINGS))
    (found,) = entry_points(group="jupyterhub.authenticators", name=c.JupyterHub.authenticator_class)
    authenticator = found.load()(config=c)
    return {"auth": authenticator, "students": students, "admin": admin, "state": state}


def _sign_in(auth, user: str, password: str):
    """What the hub's login form gets for ``user``: the authenticator's answer, then the hub's full check."""
    data = {"username": user, "password": password}
    return (asyncio.run(auth.authenticate(None, data)),
            asyncio.run(auth.get_authenticated_user(None, dict(data))))


def test_the_admin_and_the_students_each_sign_in_with_their_own_password_only(configured):
    auth, students, admin = configured["auth"], configured["students"], configured["admin"]
    assert students != admin
    for user in ("alice", "bob"):
        answer, user_model = _sign_in(auth, user, students)
        assert answer["name"] == user and user_model["name"] == user and user_model["admin"] is False
        assert _sign_in(auth, user, admin) == (None, None), "the admin's password signs in a student"
    answer, user_model = _sign_in(auth, demo.DEMO_ADMIN, admin)
    assert answer["name"] == demo.DEMO_ADMIN and user_model["admin"] is True
    assert _sign_in(auth, demo.DEMO_ADMIN, students) == (None, None), "the students' password signs in the admin"
    for wrong in ("", "wrong", students[:-1], admin + "x"):
        assert _sign_in(auth, "alice", wrong)[1] is None and _sign_in(auth, demo.DEMO_ADMIN, wrong)[1] is None
    # a name outside the demo's users gets in with no password, even the students' one
    assert _sign_in(auth, "mallory", students)[1] is None


def test_both_passwords_are_kept_in_the_private_settings_file(configured):
    path = configured["state"] / demo.SETTINGS
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    data = json.loads(path.read_text())
    assert (data["password"], data["admin_password"]) == (configured["students"], configured["admin"])


def test_the_summary_prints_the_two_passwords_on_lines_of_their_own(tmp_path):
    hub = demo.DemoHub(None, "http://127.0.0.1:8123", ("alice", "bob"), "students-pass-1234",
                       "admin-pass-" + "x" * 30, tmp_path, tmp_path / "jupyterhub.log")
    lines = hub.summary().splitlines()
    students = [line for line in lines if "students-pass-1234" in line]
    admins = [line for line in lines if "admin-pass-" in line]
    assert len(students) == 1 and len(admins) == 1 and students != admins
    assert re.match(r"\s*password:\s+students-pass-1234\s", students[0] + " ") and "admin" not in students[0]
    assert re.match(r"\s*admin password:\s+admin-pass-x{30}\s", admins[0] + " ")
    # the students' line comes first: the hub tests read the first "password:" as the students' one
    assert lines.index(students[0]) < lines.index(admins[0])


def test_generated_passwords_differ_and_the_admins_is_long():
    admins = {demo.admin_password() for _ in range(20)}
    assert len(admins) == 20 and all(len(p) >= 32 for p in admins)


def test_the_admin_name_is_no_demo_user(tmp_path):
    with pytest.raises(demo.DemoError, match="admin"):
        demo.check_users(("alice", demo.DEMO_ADMIN))
    assert demo.check_users(("alice", "bob")) == ("alice", "bob")


def test_the_docs_show_the_two_passwords():
    text = (Path(__file__).resolve().parents[1] / "docs" / "deploy.md").read_text()
    assert "admin password:" in text and "same password" not in text
