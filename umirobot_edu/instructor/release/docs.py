"""The student edition's own README files (the instructor's READMEs describe what students never get)."""
from __future__ import annotations

EDITION_README = """\
# umirobot-edu (student edition)

Jupyter courseware and a small teaching library for the **UMIRobot**, a ~70 USD
3D-printed 5-DoF arm with a gripper on an Arduino UNO, built for the course
*Teleoperated robots: the basics of design, fabrication, and control*.

Thirteen lecture notebooks build DH kinematics, quaternion errors and a
constrained QP controller step by step; the same library drives a
meshcat-visualised model of the arm or the real arm over USB serial.

This is the **student edition**: the repository you clone. Your instructors
release a new version during the term; `git pull` gets it.

## The two commands

With Python 3.10 to 3.13 (Windows and macOS: from python.org; Debian:
`python3-venv`), in this folder, one line per system:

```text
Windows (cmd or PowerShell):  py course.py         py course.py test
macOS:                        python3 course.py    python3 course.py test
Linux:                        ./course             ./course test     (or python3 course.py [test])
```

The first sets up `.venv`, installs the package with JupyterLab and cvxpy and
opens the course in JupyterLab; the second runs the tests.

`./course` copies the course into your workspace (default `~/umirobot-course`)
and opens JupyterLab at its index. Work there, not in this folder: after
`git pull`, `./course` adds the new files to your workspace and never
overwrites a file you changed.

`./course test` runs the library's tests and every lecture notebook. As root it
installs the Debian packages some tests need (Chromium, the AVR toolchain,
simavr); as a normal user it says which are missing and those tests skip.
Extra arguments go to pytest: `./course test -k quaternion -x`.

By hand (cmd, PowerShell or a shell; `.venv/bin/python` outside Windows):

```text
py -m venv .venv
.venv\\Scripts\\python -m pip install -e ".[lab,cvxpy]"
.venv\\Scripts\\python -m umirobot_edu
```

{online}
## The library in one screen

```python
from umirobot_edu import UMIRobot, connect

robot = UMIRobot()                    # the DH table of the original control code
pose = robot.fkine([0, 0.3, 0, 0, 0]) # pose.translation (m), pose.rotation [w, x, y, z]

with connect("sim") as arm:           # or connect("/dev/ttyACM0") for the real arm
    arm.set_targets([0, 0.3, 0, 0, 0], gripper=0.5)
    print(arm.read().q)
```

The real arm's port is `/dev/ttyACM0` or `/dev/ttyUSB0` on Linux,
`/dev/cu.usbmodem...`, `/dev/cu.usbserial-...` or `/dev/cu.wchusbserial...` on
macOS and `COM3` (or another COM number) on Windows: how to find it, the
`dialout` group and the CH340 driver of clone boards are in
[docs/serial-ports.md](docs/serial-ports.md).

## Commands

`umirobot-edu` (or `.venv/bin/python -m umirobot_edu`) with no command opens the course.

| command | what it does |
|---|---|
| `lab [--workspace DIR]` | copy the course into your workspace and open JupyterLab at the course index |
| `doctor` | check your set-up: Python and packages, the viewer, serial ports, the dialout group |
| `firmware build` / `firmware flash --port PORT` | build the UNO firmware with avr-gcc; upload it with avrdude (see `firmware/README.md`) |
| `board --emulate` | run the firmware on an emulated UNO (simavr) |
| `share PORT` | serve an arm to one remote client over RFC 2217 (see `docs/remote-teleoperation.md`) |
| `quiz install-key TOKEN` | install the quiz key your instructor sent you: your quiz answers are then signed as yours |
| `handin [--assignment NAME]` | bundle your quiz answers and assignment notebooks into one zip to upload to the LMS |

## Quizzes and hand-in on your own computer

On the course's JupyterHub nothing of this is needed: each quiz *Check* is
recorded by the hub, and the *Submit* button at the end of each assignment
uploads the notebook. On your own computer:

1. **Once: install your quiz key.** Your instructor sends you one line,
   `umirobot-edu quiz install-key uqk1....`; run it in a terminal in this
   folder with the course's venv: `.venv/bin/umirobot-edu quiz install-key uqk1....`
   (`.venv\\Scripts\\umirobot-edu` on Windows). From then on your quiz answers are
   signed as yours; without the key they are saved, but your instructor cannot
   tell they are yours.
2. **Hand in.** Press *Submit* at the end of the assignment notebook (it
   saves the notebook first), or, in a terminal in this folder,
   `.venv/bin/umirobot-edu handin --workspace ~/umirobot-course` (everything;
   `--assignment 01_servo_maths` for one; inside the workspace `--workspace`
   is not needed). It writes
   `handins/handin-YOURID-...-YYYYMMDDTHHMMSSZ.zip` (your quiz answers and the
   notebook(s)), says where it is, and never overwrites an earlier one.
   Upload that zip to the assignment on the course's LMS (Moodle or Canvas).

## Layout

- `lectures/` the thirteen notebooks and their exercise checks (`lecture_checks/`);
- `assignments/` the graded assignments, one notebook each (see `assignments/README.md`);
- `quizzes/` the weekly quizzes, taken in each lecture's last cell;
- `umirobot_edu/` the library; `firmware/` the UNO sketch; `docs/` the guides;
  `tests/` the library's tests; `deploy/jupyterhub/image/` what the course's
  JupyterHub installs, and `deploy/jupyterhub/values.yaml` its Kubernetes settings.

## Sources

The robot's facts come from the UMIRobot paper (Marinho, Lin, Zhao) and its
public documentation (`docs/robot-facts.md`); the original UMIRobot software is
GPL-3.0 and no line of it is copied here. [CHANGELOG.md](CHANGELOG.md) says
what changed.

## Licence

- **Code: MIT** ([LICENSE](LICENSE)): the library, the firmware, the tests, the
  course scripts, and the code cells of the notebooks.
- **Text: CC BY 4.0** ([LICENSES/CC-BY-4.0.txt](LICENSES/CC-BY-4.0.txt)): the
  text of the lecture notebooks (their Markdown cells), the quizzes' text and
  the documentation (`docs/` and the README files).

To reuse the text, credit "the umirobot-edu authors", name the licence with a
link to it (<https://creativecommons.org/licenses/by/4.0/>), say where the
original is, and say what you changed. To cite the software, or the UMIRobot
paper it is built on, use [CITATION.cff](CITATION.cff).
"""



def edition_readme(online: str) -> str:
    """:data:`EDITION_README` with its section on Binder and Colab (:func:`.binder.readme_section`)."""
    return EDITION_README.replace("{online}", online.rstrip("\n") + "\n")


ASSIGNMENTS_README = """\
# Graded assignments

One folder per assignment: the notebook you complete and hand in, and
`assignment.json` (its title and the functions that are graded). Each
notebook ends with a *Hand in* cell: its *Submit* button uploads the notebook
on the course's JupyterHub, and on your own computer makes the zip to upload
to the LMS (`umirobot-edu handin`; see the edition's README). Replace each
`raise NotImplementedError(...)` with your code; keep every function's name
and `def` line. The cells at the end run a few public checks; more tests run
when your notebook is graded. The packages listed as `forbidden_imports` in
`assignment.json` may not be imported by your code (they would compute the
answer for you).

Open the notebooks from your course workspace (`./course`), not from this
folder, so `git pull` never conflicts with your work.
"""

QUIZZES_README = """\
# Weekly quizzes

`NN_name.quiz.json` is the quiz of lecture NN, taken in that lecture's last
cell: every "Check" is saved to `responses/` next to the quiz in your
workspace. The file holds no answer in clear, only what the notebook needs to
say right or wrong at once.

Install the quiz key your instructor sent you once
(`umirobot-edu quiz install-key uqk1....`), so your answers are signed as
yours, and hand them in with `umirobot-edu handin` (or the *Submit* button of
an assignment notebook): it bundles `responses/` and your assignment notebooks
into one zip to upload to the LMS. On the course's JupyterHub none of this is needed.
"""

QUIZZES_README_HUB = """\
# Weekly quizzes

`NN_name.quiz.json` is the quiz of lecture NN, taken in that lecture's last
cell **on the course's JupyterHub**: each "Check" goes to the hub's quiz
service, which says right or wrong, shows the explanation and records your
answer under your hub name (that record is the one graded; the first answer
to each question counts). The file holds the questions only: no answer, no
hash of one, no explanation. Opened anywhere else, the quiz says it needs the
hub; no key is needed or asked for.
"""
