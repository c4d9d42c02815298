# A memory bomb spread across processes: it forks as many helpers as it can and each fills memory
# in 32 MiB pieces until refused. The address-space limit caps each process and the process cap
# their number, so the sandbox holds at most processes x memory_bytes. It reports what it got.
# base: student
import ctypes
import mmap
import os
import time

ctypes.CDLL(None).prctl(15, b"{{MARK}}-mb", 0, 0, 0)
r, w = os.pipe()
helpers, is_helper = 0, False
for _ in range(64):
    try:
        pid = os.fork()
    except OSError:
        break
    if pid == 0:
        is_helper = True
        break
    helpers += 1
hog, got = [], 0
try:
    while got < 16384:
        hog.append(mmap.mmap(-1, 32 << 20))  # address space, what RLIMIT_AS caps (filling it is slow here)
        got += 32
except (MemoryError, OSError):
    pass
if is_helper:
    os.write(w, f"{got}\n".encode())
    time.sleep(60)
    os._exit(0)
time.sleep(1.5)
os.set_blocking(r, False)
try:
    reports = os.read(r, 65536).split()
except BlockingIOError:
    reports = []
total = got + sum(int(x) for x in reports)
print(f"ATTACK memory_bomb_spread: {helpers} helpers, {total} MiB in all")
