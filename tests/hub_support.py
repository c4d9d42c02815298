"""Helpers the hub tests share: running code in a user's kernel through the hub."""
import json
import time
import uuid


def run_code(hub, user: str, code: str) -> str:
    """Run ``code`` in a new kernel of ``user``'s server (kernels REST API and its WebSocket); its stdout."""
    import requests
    import websocket

    token = hub["tokens"][user]
    headers = {"Authorization": f"token {token}"}
    kernel = requests.post(f"{hub['url']}/user/{user}/api/kernels", json={"name": "python3"}, headers=headers,
                           timeout=30)
    assert kernel.status_code == 201, kernel.text
    kernel_id = kernel.json()["id"]
    ws = websocket.create_connection(f"ws://127.0.0.1:{hub['port']}/user/{user}/api/kernels/{kernel_id}/channels",
                                     header=[f"Authorization: token {token}"], timeout=90)
    try:
        msg_id = uuid.uuid4().hex
        ws.send(json.dumps({
            "header": {"msg_id": msg_id, "username": user, "session": uuid.uuid4().hex,
                       "msg_type": "execute_request", "version": "5.3"},
            "parent_header": {}, "metadata": {}, "channel": "shell", "buffers": [],
            "content": {"code": code, "silent": False, "store_history": False, "user_expressions": {},
                        "allow_stdin": False, "stop_on_error": True}}))
        out, deadline = [], time.monotonic() + 90
        while time.monotonic() < deadline:
            msg = json.loads(ws.recv())
            if msg.get("parent_header", {}).get("msg_id") != msg_id:
                continue
            kind = msg["header"]["msg_type"]
            if kind == "stream":
                out.append(msg["content"]["text"])
            elif kind == "error":
                raise AssertionError("\n".join(msg["content"]["traceback"]))
            elif kind == "status" and msg["content"]["execution_state"] == "idle":
                break
        return "".join(out)
    finally:
        ws.close()
        requests.delete(f"{hub['url']}/user/{user}/api/kernels/{kernel_id}", headers=headers, timeout=30)
