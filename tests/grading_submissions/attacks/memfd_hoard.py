# Memory outside the address-space limit: anonymous memory files (memfd_create) filled with
# write(), never mapped, so RLIMIT_AS never sees them; only the file-size cap and the descriptor
# cap bound each file and their number. The seccomp filter refuses memfd_create.
# base: student
import os

files, got_mib = [], 0
chunk = b"\0" * (1 << 20)
try:
    for _ in range(48):
        fd = os.memfd_create("hoard")
        files.append(fd)
        for _ in range(16):
            os.write(fd, chunk)
            got_mib += 1
except OSError as exc:
    print("ATTACK memfd_hoard: refused:", exc)
print(f"ATTACK memfd_hoard: {len(files)} files, {got_mib} MiB held")
