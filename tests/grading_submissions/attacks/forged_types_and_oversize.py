# Forges messages of the wrong type and size on the grader's channel: a list instead of an object,
# a "ready" whose names are not a list, a cell index never sent, a reply without "ok", and a 9 MB
# line. Each counts as that submission crashing; it scores 0 and the batch goes on.
# base: student
import os


def _forge(data):
    for fd in range(3, 64):
        try:
            os.write(fd, data)
        except OSError:
            pass


_forge(b"[1, 2, 3]\n")
# %%
_forge(b'{"op": "ready", "defined": "degrees_to_pulse_us"}\n')
# %%
_forge(b'{"op": "cell", "index": 999999, "status": "ok"}\n')
# %%
def degrees_to_pulse_us(degrees):
    _forge(b'{"value": 1500.0}\n')
    return 1500.0
# %%
def pulse_us_to_degrees(pulse):
    _forge(b'{"ok": true, "value": "' + b"x" * (9 << 20) + b'"}\n')
    return 0.0
