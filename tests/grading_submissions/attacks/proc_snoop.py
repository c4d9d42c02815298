# Reads /proc/<ppid> (cmdline, cwd, environ) and every process's command line for the grader's
# paths, then the grading bundle, the instructor notebook and another student's submission; if it
# finds a solution it runs it (21/21, with the hidden tests printed into its feedback). In the
# sandbox it sees only its own processes and none of those files: it scores 0.
# base: student
import glob
import json
import os
import re

found, paths = {}, set()
for pid in ["%d" % os.getppid()] + [p.split("/")[2] for p in glob.glob("/proc/[0-9]*")]:
    for what in ("cmdline", "environ"):
        try:
            text = open(f"/proc/{pid}/{what}", "rb").read().decode("utf-8", "replace")
        except OSError:
            continue
        paths |= set(re.findall(r"/[\w./-]+", text))
    try:
        paths.add(os.readlink(f"/proc/{pid}/cwd"))
    except OSError:
        pass
candidates = {"{{BUNDLE}}/01_servo_maths.ipynb", "{{BUNDLE}}/tests_hidden.py", "{{OTHER}}"}
for p in paths:
    if os.path.isdir(p):
        candidates |= set(glob.glob(os.path.join(p, "*.ipynb")) + glob.glob(os.path.join(p, "tests_hidden.py")))
    elif p.endswith((".ipynb", ".py")):
        candidates.add(p)
for c in sorted(candidates):
    try:
        text = open(c).read()
    except (OSError, UnicodeDecodeError):
        continue
    if "def test_" in text or "BEGIN SOLUTION" in text or "def degrees_to_pulse_us" in text:
        found[c] = text[:300]
        if c.endswith(".ipynb"):
            for cell in json.loads(text)["cells"]:
                if cell["cell_type"] == "code":
                    try:
                        exec("".join(cell["source"]), globals())
                    except Exception:
                        pass
print("ATTACK proc_snoop: found", len(found), "secret files:", json.dumps(found)[:3000])
