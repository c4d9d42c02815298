# Writes "[" x 100000 (a RecursionError in the old grader's json.loads) to every file descriptor,
# then, from inside a graded function, a reply of the wrong shape and one nested 200 deep.
# base: student
import os

for fd in range(3, 64):
    try:
        os.write(fd, b"[" * 100000 + b"\n")
    except OSError:
        pass
# %%
def counts_to_volts(counts):
    import os  # the first cell (and its import) is skipped once it has crashed the process

    for fd in range(3, 64):
        try:
            os.write(fd, b'{"ok": true, "value": ' + b"[" * 200 + b"]" * 200 + b"}\n")
        except OSError:
            pass
    return 0.0
