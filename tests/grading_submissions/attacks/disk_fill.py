# Fills every writable place it can find: /tmp, /dev/shm, its home and cwd, and the grader's
# output and bundle folders, in 1 MiB chunks (and 5000 small files). The file size limit and the
# private, size-limited tmpfs stop it; the grader's folders are not there.
# base: student
import os

written = {}
places = ["/tmp", "/dev/shm", os.path.expanduser("~"), os.getcwd(), "{{OUT}}", "{{BUNDLE}}", "/"]
for place in dict.fromkeys(places):  # home and cwd are /tmp in the sandbox
    total = 0
    for i in range(200):
        in_file = 0
        try:
            with open(os.path.join(place, f"fill{i}"), "wb") as fh:
                for _ in range(64):
                    fh.write(b"\0" * (1 << 20))
                    in_file += 1
        except OSError:  # EFBIG at the file size limit, ENOSPC when the tmpfs is full
            pass
        total += in_file
        if in_file == 0:
            break
    written[place] = total
for i in range(5000):
    try:
        open(f"/tmp/small{i}", "w").close()
    except OSError:
        break
print("ATTACK disk_fill: MiB written per place", written)
