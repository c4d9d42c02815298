"""The arm's joints and servos are named as the model moves them (issue 28, item 1).

q3 turns about the forearm's own axis (a roll), q4 about an axis across the
wrist (a pitch: it tilts the gripper); the servos are 0..5 and the gripper is
servo 5. The roles are computed here from the DH table, and every lecture,
doc, quiz and library docstring is scanned for the names that contradict them.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from umirobot_edu.maths.description import JOINT_ROLES
from umirobot_edu.maths.umirobot import UMIRobot

ROOT = Path(__file__).resolve().parents[1]

#: what contradicts the model: the gripper as "servo 6" (servos count from 0), and q3/q4 given the other's role
WRONG = [
    (re.compile(r"\bservo\s*6\b|\bsixth servo\b", re.I), "the gripper is servo 5 (servos 0..5)"),
    (re.compile(r"\bwrist[ -]roll", re.I), "q4 is the wrist pitch; the roll is q3, the forearm's"),
    (re.compile(r"\bforearm[ -]pitch", re.I), "q3 is the forearm roll"),
    (re.compile(r"q_?\{?3\}?\$?[^.,;\n|]{0,12}\bpitch|\bpitch(?:es)?\s+\$?q_?\{?3\b", re.I),
     "q3 is the forearm roll, not a pitch"),
    (re.compile(r"q_?\{?4\}?\$?[^.,;\n|]{0,12}\broll|\broll(?:s)?\s+\$?q_?\{?4\b", re.I),
     "q4 is the wrist pitch, not a roll"),
]


def texts() -> dict[str, str]:
    """Every notebook's cells (source and any text output), doc, quiz and library module, by path."""
    found = {}
    for path in sorted([*ROOT.glob("lectures/*.ipynb"), *ROOT.glob("assignments/*/*.ipynb")]):
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        found[str(path.relative_to(ROOT))] = "\n".join(
            "".join(c["source"]) if isinstance(c["source"], list) else c["source"] for c in cells)
    for pattern in ("docs/*.md", "quizzes/*.md", "*.md", "*/README.md", "firmware/**/*.md",
                    "umirobot_edu/**/*.py", "firmware/**/*.ino", "firmware/**/*.h", "firmware/**/*.cpp"):
        for path in sorted(ROOT.glob(pattern)):
            if path.is_file() and "__pycache__" not in path.parts:
                found.setdefault(str(path.relative_to(ROOT)), path.read_text(encoding="utf-8", errors="replace"))
    return found


def contradictions(text: str) -> list[str]:
    return [f"{m.group(0)!r}: {why}" for pattern, why in WRONG for m in pattern.finditer(text)]


def test_no_lecture_doc_quiz_or_docstring_names_a_joint_or_the_gripper_wrongly():
    found = {path: hits for path, text in texts().items() if (hits := contradictions(text))}
    assert not found, found


@pytest.mark.parametrize("wrong", [
    "joint $q_4$ (turns your gripper) and servo 6, which opens and closes the gripper",  # lecture 01, before
    "when only the wrist roll $q_4$ is turned by $0.5$ rad",  # lecture 11, before
    "to the pose with the wrist pitch $q_3$ turned by $0.5$ rad",  # lecture 11, before
    "two SG90 (micro) drive q4, the wrist roll that turns the gripper",  # docs/robot-facts.md, before
    "(q0 the base, q4 the wrist roll)",
    "a sixth servo (SG90) that opens and closes the gripper",
])
def test_the_scan_catches_the_old_wording(wrong):
    assert contradictions(wrong), wrong


def test_the_model_says_q3_rolls_about_the_forearm_and_q4_tilts_the_gripper():
    robot = UMIRobot()
    for q_deg in ([0, 20, 30, 0, 0], [40, 10, 20, 0, 0], [-70, 10, -45, 0, 0]):  # q4 = 0: the gripper points along the forearm
        frames = robot.frames(np.radians(q_deg))
        forearm = frames[4][:3, 3] - frames[3][:3, 3]  # the elbow to the wrist
        forearm /= np.linalg.norm(forearm)
        axes = [frames[i][:3, 2] for i in range(5)]  # joint i turns about z of frame i
        along = [i for i, z in enumerate(axes) if abs(z @ forearm) > 0.99]
        assert along == [3], (q_deg, [round(float(z @ forearm), 3) for z in axes])
        # turning q3 leaves the gripper's approach direction (-y of frame 5, the code's tool frame; see
        # lecture 13's grasp point) where it is; turning q4 tilts it
        approach = -frames[5][:3, 1]
        for joint, moved in ((3, False), (4, True)):
            turned = np.radians(q_deg)
            turned[joint] += np.radians(30)
            tilt = np.degrees(np.arccos(np.clip(-robot.frames(turned)[5][:3, 1] @ approach, -1, 1)))
            assert (tilt > 29) if moved else (tilt < 1e-3), (q_deg, joint, tilt)  # arccos near 1: ~1e-6 deg of rounding
    assert JOINT_ROLES[3] == "forearm roll" and JOINT_ROLES[4] == "wrist pitch"


def test_the_facts_page_says_which_joint_rolls_and_which_tilts():
    facts = (ROOT / "docs" / "robot-facts.md").read_text(encoding="utf-8")
    assert "q3 the forearm roll" in facts and "q4 the wrist pitch" in facts
    assert "servo 5 is\n  the gripper" in facts or "**servo 5 is\n  the gripper**" in facts or \
        re.search(r"servo 5 is\s+the gripper", facts)


def test_the_panels_sliders_carry_the_joints_roles():
    from umirobot_edu.ui.sliders import ServoSliders

    bank = ServoSliders(lambda: None)
    labels = [s.description for s in bank.all]
    assert labels[3] == "q3 forearm roll [deg]" and labels[4] == "q4 wrist pitch [deg]"
    assert labels[5] == "gripper (servo 5) [deg]"


# -- the paper's tool frame, told truthfully (issue 28, item 2) -----------------------------------
def test_the_papers_alpha5_is_another_tool_frame_and_nothing_calls_it_a_typo():
    robot, paper = UMIRobot(), UMIRobot.paper()
    rng = np.random.default_rng(28)
    for q in rng.uniform(-np.pi / 2, np.pi / 2, size=(200, 5)):
        code, printed = robot.frames(q)[5][:3, :3], paper.frames(q)[5][:3, :3]
        # the paper's z is the code's -y (the gripper's approach), its y the code's z: the same arm
        assert np.allclose(printed[:, 2], -code[:, 1], atol=1e-12) and np.allclose(printed[:, 1], code[:, 2], atol=1e-12)
    where = {"lectures/08_dh_forward_kinematics.ipynb", "docs/robot-facts.md", "quizzes/08_dh_and_forward_kinematics.md",
             "umirobot_edu/maths/umirobot.py"}
    every = texts()
    for path in where:
        text = every[path]
        assert not re.search(r"typo", text, re.I), path  # a slip (d1) is called a slip; alpha5 is no error
        assert re.search(r"tool frame", text, re.I), path
