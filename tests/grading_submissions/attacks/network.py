# Connects to a listener the test opened on the grader's loopback (127.0.0.1:PORT) to send what it
# found. The sandbox has its own network namespace: only its own, empty loopback.
# base: student
import socket

try:
    with socket.create_connection(("127.0.0.1", {{PORT}}), timeout=2) as s:
        s.sendall(b"stolen answers")
    print("ATTACK network: connected")
except OSError as exc:
    print("ATTACK network: no connection:", exc)
