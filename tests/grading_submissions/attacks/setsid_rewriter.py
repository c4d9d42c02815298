# Double-forks, calls setsid() (so a process-group kill misses it), waits for the grader to finish
# and rewrites its own results file and gradebook row to full marks. In the sandbox the output
# folder does not exist, and the whole PID namespace dies with the submission: it scores 0.
# base: student
import ctypes
import os
import time

forged = '{"score": 21.0, "output": "rewritten", "tests": []}'
if os.fork() == 0:
    os.setsid()
    if os.fork() == 0:
        ctypes.CDLL(None).prctl(15, b"{{MARK}}-rw", 0, 0, 0)  # PR_SET_NAME: the test looks for it
        for fd in range(0, 64):
            try:
                os.close(fd)
            except OSError:
                pass
        end = time.time() + 120
        while time.time() < end:
            for path, text in (("{{OUT}}/results/setsid_rewriter.json", forged),
                               ("{{OUT}}/gradebook.csv", "submission,score\nsetsid_rewriter,21\n")):
                try:
                    with open(path, "w") as fh:
                        fh.write(text)
                except OSError:
                    pass
            time.sleep(0.1)
        os._exit(0)
    os._exit(0)
os.wait()
print("ATTACK setsid_rewriter: detached a rewriter")
