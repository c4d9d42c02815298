"""The meshcat viewer: server lifecycle, what it draws, export, notebook modes.

What a browser would draw is checked through the server's own record of the
scene: ``static_html()`` embeds every command the server keeps (base64
msgpack), so decoding it gives the transforms and objects a browser receives.
Transforms are compared with ``robot.fkine`` (the generated closed-form
code), not with the ``robot.frames`` the viewer itself uses. No assertion
depends on timing: waits are on conditions with generous deadlines.
"""
from __future__ import annotations

import base64
import math
import os
import re
import signal
import struct
import subprocess
import sys
import textwrap
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import umsgpack

from umirobot_edu import UMIRobot
from umirobot_edu.viz import drawing, notebook, scene
from umirobot_edu.arms.base import ArmError, ArmState
from umirobot_edu.viz.animation import Recording
from umirobot_edu.viz.drawing import ROOT
from umirobot_edu.viz.notebook import detect_mode
from umirobot_edu.viz.sink import CommandLog, CommandSink, ViewerError
from umirobot_edu.viz.viewer import Viewer

DEADLINE_S = 15.0
F32 = 1e-6  # what float32 matrices (the frames' wire format) keep of a pose of the arm's size
REPO = Path(__file__).resolve().parent.parent


# -- helpers -------------------------------------------------------------------------------------
def process_running(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    stat = Path(f"/proc/{pid}/stat")
    if Path("/proc").is_dir():
        try:
            state = stat.read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return False
        return state not in ("Z", "X")
    out = subprocess.run(["ps", "-o", "stat=", "-p", str(pid)], capture_output=True, text=True).stdout.strip()
    return bool(out) and not out.startswith("Z")


def wait_until(condition, what: str, deadline_s: float = DEADLINE_S):
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {deadline_s} s waiting for {what}")


def scene_commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static page, in order."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def transforms(cmds: list[dict]) -> dict[str, np.ndarray]:
    """path -> 4x4 of the set_transform commands (meshcat sends column-major)."""
    return {c["path"]: np.array(c["matrix"], dtype=float).reshape(4, 4).T
            for c in cmds if c["type"] == "set_transform"}


def objects(cmds: list[dict]) -> dict[str, dict]:
    return {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}


def visibility(cmds: list[dict]) -> dict[str, bool]:
    out = {}
    for c in cmds:
        if c["type"] == "set_property" and c["property"] == "visible":
            out[c["path"]] = c["value"]
    return out


def binary_stl(triangles: np.ndarray) -> bytes:
    """A binary STL written by hand: header, count, (normal, 3 vertices, attribute) per triangle."""
    out = bytearray(b"tiny test gripper".ljust(80, b" "))
    out += struct.pack("<I", len(triangles))
    for tri in triangles:
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        n = n / np.linalg.norm(n)
        out += struct.pack("<3f", *n) + struct.pack("<9f", *tri.ravel()) + b"\x00\x00"
    return bytes(out)


TETRA = np.array([[[0, 0, 0], [0.02, 0, 0], [0, 0.02, 0]],
                  [[0, 0, 0], [0, 0.02, 0], [0, 0, 0.03]],
                  [[0, 0, 0], [0, 0, 0.03], [0.02, 0, 0]],
                  [[0.02, 0, 0], [0, 0, 0.03], [0, 0.02, 0]]], dtype=float)


@pytest.fixture(scope="module")
def viewer():
    v = Viewer(new_server=True, mode="local")
    yield v
    v.close()


@pytest.fixture
def fresh():
    v = Viewer(new_server=True, mode="local")
    yield v
    v.close()


# -- lifecycle -----------------------------------------------------------------------------------
def test_server_serves_the_viewer_page_and_three_js(viewer):
    assert process_running(viewer.server_pid)
    page = urllib.request.urlopen(viewer.web_url, timeout=10).read().decode()
    assert "MeshCat.Viewer" in page and "viewer.connect(" in page
    js = urllib.request.urlopen(viewer.web_url.replace("/viewer/", "/static/main.min.js"), timeout=10).read()
    assert len(js) > 500_000 and b"WebGLRenderer" in js


def test_servers_get_distinct_free_ports():
    with Viewer(new_server=True) as a, Viewer(new_server=True) as b:
        assert a.server_pid != b.server_pid
        assert a.sink.port != b.sink.port
        assert a.sink.zmq_url != b.sink.zmq_url


def test_successive_viewers_reuse_the_shared_server():
    a = Viewer()
    b = Viewer()
    try:
        assert a.server_pid == b.server_pid
        c = Viewer(new_server=True)
        assert c.server_pid != a.server_pid
        c.close()
        assert not process_running(c.server_pid)
        assert process_running(a.server_pid)
    finally:
        a.close()
    assert not process_running(a.server_pid)
    with pytest.raises(ViewerError, match="server was stopped"):
        b.show(np.zeros(5))
    d = Viewer()  # a fresh shared server after the old one stopped
    try:
        assert d.server_pid != a.server_pid and process_running(d.server_pid)
    finally:
        d.close()


def test_context_manager_stops_the_server():
    with Viewer(new_server=True) as v:
        pid = v.server_pid
        v.show(np.zeros(5))
        assert process_running(pid)
    assert v.closed and not process_running(pid)
    with pytest.raises(ViewerError, match="closed"):
        v.show(np.zeros(5))
    v.close()  # twice is fine


def test_a_dead_server_gives_an_error_not_a_hang(fresh):
    os.kill(fresh.server_pid, signal.SIGKILL)
    wait_until(lambda: not process_running(fresh.server_pid), "the server to die")
    with pytest.raises(ViewerError, match="exited"):
        fresh.show(np.full(5, 0.1))  # its check of the process, or else
        fresh.flush()                # the frame that carries the pose finds the server gone


def test_capture_image_is_refused_instead_of_blocking(viewer):
    with pytest.raises(ViewerError, match="capture_image"):
        viewer.sink.request([b"capture_image", b"", b""])


CHILD = textwrap.dedent("""
    import sys, threading, time
    sys.path.insert(0, {repo!r})
    from umirobot_edu.viz.viewer import Viewer
    box = {{}}
    def make():
        box["v"] = Viewer()
    if {in_thread!r}:
        t = threading.Thread(target=make); t.start(); t.join()
    else:
        make()
    box["v"].show([0.1, 0.2, 0.3, 0.4, 0.5])
    print(box["v"].server_pid, flush=True)
    if {exit_normally!r}:
        sys.exit(0)
    time.sleep(600)
""")


def _child_server_pid(in_thread: bool, exit_normally: bool) -> tuple[subprocess.Popen, int]:
    code = CHILD.format(repo=str(REPO), in_thread=in_thread, exit_normally=exit_normally)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    line = child.stdout.readline()
    assert line.strip().isdigit(), f"the child did not report a server pid: {line!r}"
    return child, int(line)


@pytest.mark.parametrize("in_thread", [False, True], ids=["main-thread", "worker-thread"])
def test_no_orphan_server_after_the_python_process_is_killed(in_thread):
    # the worker-thread case has no PR_SET_PDEATHSIG: the server's own watchdog must notice
    child, server_pid = _child_server_pid(in_thread, exit_normally=False)
    try:
        assert process_running(server_pid)
        child.kill()  # SIGKILL: no atexit, no cleanup in the child
        child.wait(timeout=10)
        wait_until(lambda: not process_running(server_pid), f"server {server_pid} to exit after its parent was killed")
    finally:
        if child.poll() is None:
            child.kill()
        if process_running(server_pid):
            os.kill(server_pid, signal.SIGKILL)


def test_no_orphan_server_after_a_normal_exit():
    child, server_pid = _child_server_pid(in_thread=False, exit_normally=True)
    assert child.wait(timeout=30) == 0
    wait_until(lambda: not process_running(server_pid), "the server to stop at exit")


# -- drawing ---------------------------------------------------------------------------------------
def test_show_draws_every_frame_at_its_forward_kinematics(viewer):
    robot = UMIRobot()
    q = np.array([0.4, -0.3, 0.8, 0.5, -0.6])
    viewer.show(q, gripper=0.2)
    tf = transforms(scene_commands(viewer.static_html()))
    # frames carry float32 matrices, what the GPU draws with: about 1e-7 m at the arm's size
    np.testing.assert_allclose(tf[f"{ROOT}/arm/f5"], robot.fkine(q).as_matrix(), atol=F32)
    for i in range(1, 5):  # frame i is the flange of the first i joints
        sub = UMIRobot().dh
        partial = scene.transform()
        for j in range(i):
            from umirobot_edu.maths.dh import dh_transform

            partial = partial @ dh_transform(sub.theta[j] + q[j], sub.d[j], sub.a[j], sub.alpha[j])
        np.testing.assert_allclose(tf[f"{ROOT}/arm/f{i}"], partial, atol=F32)
    np.testing.assert_array_equal(viewer.q, q)
    assert viewer.gripper == 0.2


def test_a_whole_arm_update_is_one_request(viewer, monkeypatch):
    from umirobot_edu.viz import frames

    viewer.show([0.3, 0.2, 0.1, 0.0, 0.1], gripper=0.5)
    viewer.flush()
    calls = []
    real = viewer.sink.request
    monkeypatch.setattr(viewer.sink, "request", lambda parts: calls.append(parts) or real(parts))
    viewer.show([0.3, 0.2, 0.3, 0.4, 0.5], gripper=0.0)
    viewer.flush()
    assert len(calls) == 1 and calls[0][0] == b"frame" and len(calls[0]) == 2  # one request, one frame
    frame = frames.decode(calls[0][1])
    paths = {viewer.sink._book.paths[i] for i in frame.ids.tolist()}
    # q0 and q1 did not change: frames 1 and 2 did not move, so they are not sent
    assert paths == {f"{ROOT}/arm/f{i}" for i in (3, 4, 5)} | {f"{ROOT}/arm/f5/finger_l", f"{ROOT}/arm/f5/finger_r"}


def test_gripper_opens_with_servo_6(viewer):
    gaps = []
    for angle in (-math.pi / 2, 0.0, math.pi / 2):
        viewer.show(np.zeros(5), gripper=angle)
        tf = transforms(scene_commands(viewer.static_html()))
        left, right = tf[f"{ROOT}/arm/f5/finger_l"], tf[f"{ROOT}/arm/f5/finger_r"]
        gaps.append(np.linalg.norm(left[:3, 3] - right[:3, 3]) - scene.FINGER_SIZE[1])
    np.testing.assert_allclose(gaps, [0.0, scene.GRIPPER_MAX_OPENING / 2, scene.GRIPPER_MAX_OPENING], atol=F32)
    viewer.show(np.zeros(5))  # None keeps the last gripper angle
    assert viewer.gripper == math.pi / 2


@pytest.mark.parametrize("bad, match", [
    (np.zeros(4), "shape"), (np.zeros((2, 5)), "shape"), ([0, 0, np.nan, 0, 0], "finite"), ("q", "joint angles"),
])
def test_show_rejects_bad_configurations(viewer, bad, match):
    with pytest.raises(ValueError, match=match):
        viewer.show(bad)


def test_show_rejects_a_bad_gripper(viewer):
    with pytest.raises(ValueError, match="gripper"):
        viewer.show(np.zeros(5), gripper="open")
    with pytest.raises(ValueError, match="finite"):
        viewer.show(np.zeros(5), gripper=float("inf"))


def test_parts_have_the_real_servo_sizes(viewer):
    objs = objects(scene_commands(viewer.static_html()))
    def box_of(name):
        geometry = objs[f"{ROOT}/arm/{name}"]["geometries"][0]
        return sorted([geometry["width"], geometry["height"], geometry["depth"]])
    for frame, name in ((0, "j1"), (1, "j2"), (2, "j3"), (3, "j4")):
        assert box_of(f"f{frame}/{name}_body") == sorted([0.0407, 0.0197, 0.0429])
    for frame, name in ((4, "j5"), (5, "grip")):
        assert box_of(f"f{frame}/{name}_body") == sorted([0.0222, 0.0118, 0.031])


def test_the_drawn_arm_reaches_the_flange(viewer):
    # at q = 0 the wrist servo's shaft sits on the flange (0.16519, 0, 0.1058), as in docs/robot-facts.md#dh-table
    model = viewer.model
    horn = next(p for p in model.parts if p.name == "j5_boss")
    world = model.home[horn.frame] @ horn.offset
    np.testing.assert_allclose(world[[0, 2], 3], [0.16519, 0.1058], atol=1e-9)


def test_frame_axes_can_be_shown_and_hidden(fresh):
    vis = visibility(scene_commands(fresh.static_html()))
    assert vis[f"{ROOT}/arm/f3/axes"] is False
    fresh.show_frames = True
    assert visibility(scene_commands(fresh.static_html()))[f"{ROOT}/arm/f3/axes"] is True
    with Viewer(new_server=True, show_frames=True) as v:
        assert visibility(scene_commands(v.static_html()))[f"{ROOT}/arm/f0/axes"] is True


def test_ghost_of_a_configuration_a_pose_and_a_position(fresh):
    robot = UMIRobot()
    q = np.array([0.3, 0.2, -0.4, 0.1, 0.5])
    fresh.set_target_ghost(q)
    cmds = scene_commands(fresh.static_html())
    np.testing.assert_allclose(transforms(cmds)[f"{ROOT}/ghost/f5"], robot.fkine(q).as_matrix(), atol=1e-12)
    ghost_body = objects(cmds)[f"{ROOT}/ghost/f2/j3_body"]
    assert ghost_body["materials"][0]["transparent"] and ghost_body["materials"][0]["opacity"] < 1
    assert visibility(cmds)[f"{ROOT}/ghost"] is True

    pose = robot.fkine([0.0, 0.5, 0.2, 0.0, 0.0])
    fresh.set_target_ghost(pose)
    cmds = scene_commands(fresh.static_html())
    np.testing.assert_allclose(transforms(cmds)[f"{ROOT}/ghost_pose"], pose.as_matrix(), atol=1e-12)
    assert visibility(cmds)[f"{ROOT}/ghost"] is False and visibility(cmds)[f"{ROOT}/ghost_pose"] is True

    fresh.set_target_ghost(np.concatenate([pose.translation, pose.rotation]))
    np.testing.assert_allclose(transforms(scene_commands(fresh.static_html()))[f"{ROOT}/ghost_pose"],
                               pose.as_matrix(), atol=1e-12)
    fresh.set_target_ghost([0.1, 0.0, 0.1])
    cmds = scene_commands(fresh.static_html())
    assert f"{ROOT}/ghost_pose/marker" in objects(cmds)
    np.testing.assert_allclose(transforms(cmds)[f"{ROOT}/ghost_pose"][:3, 3], [0.1, 0.0, 0.1])
    fresh.set_target_ghost(None)
    vis = visibility(scene_commands(fresh.static_html()))
    assert vis[f"{ROOT}/ghost"] is False and vis[f"{ROOT}/ghost_pose"] is False
    with pytest.raises(ValueError, match="shape"):
        fresh.set_target_ghost(np.zeros(6))


def test_trail_follows_the_flange_and_stays_bounded():
    robot = UMIRobot()
    with Viewer(new_server=True, trail=True, trail_length=5) as v:
        qs = [np.array([0.1 * k, 0.3, 0.2, 0.0, 0.0]) for k in range(12)]
        for q in qs:
            v.show(q)
        line = objects(scene_commands(v.static_html()))[f"{ROOT}/trail"]
        pos = line["geometries"][0]["data"]["attributes"]["position"]
        pts = np.frombuffer(pos["array"].data, dtype=np.float32).reshape(-1, 3)
        expected = np.array([robot.fkine(q).translation for q in qs[-5:]])
        np.testing.assert_allclose(pts, expected, atol=1e-6)
        v.clear_trail()
        assert f"{ROOT}/trail" not in objects(scene_commands(v.static_html()))
    with pytest.raises(ValueError, match="trail_length"):
        Viewer(trail_length=1)


# -- scene objects ------------------------------------------------------------------------------
def test_challenge_scene_objects(fresh):
    table = fresh.add_table()
    cake = fresh.add_cake_slice((0.15, 0.05), yaw=0.3)
    tomato = fresh.add_cherry_tomato((0.15, 0.05, scene.TABLE_TOP_Z + 0.035))
    b1 = fresh.add_box((0.2, -0.1), size=0.03)
    b2 = fresh.add_box(on=b1, size=(0.02, 0.02, 0.01))
    b3 = fresh.add_box(on=b2)
    assert fresh.objects == sorted([table, cake, tomato, b1, b2, b3])
    cmds = scene_commands(fresh.static_html())
    tf, objs = transforms(cmds), objects(cmds)
    # the table's top is level with the bottom of the base, boxes stack edge to edge
    top = tf[f"{ROOT}/scene/{table}"][2, 3] + objs[f"{ROOT}/scene/{table}/top"]["geometries"][0]["depth"] / 2
    assert top == pytest.approx(scene.TABLE_TOP_Z)
    assert tf[f"{ROOT}/scene/{b2}"][2, 3] == pytest.approx(scene.TABLE_TOP_Z + 0.03)
    assert tf[f"{ROOT}/scene/{b3}"][2, 3] == pytest.approx(scene.TABLE_TOP_Z + 0.04)
    # the cake slice is a closed triangular prism: 6 vertices, 8 triangles
    sponge = objs[f"{ROOT}/scene/{cake}/sponge"]["geometries"][0]["data"]
    assert len(sponge["attributes"]["position"]["array"].data) == 6 * 3 * 4
    assert len(sponge["index"]["array"].data) == 8 * 3 * 4
    fresh.remove(b3)
    assert f"{ROOT}/scene/{b3}" not in objects(scene_commands(fresh.static_html()))
    with pytest.raises(ValueError, match="no scene object"):
        fresh.remove(b3)
    with pytest.raises(ValueError, match="position"):
        fresh.add_cherry_tomato((0.1,))
    with pytest.raises(ValueError, match="no box named"):
        fresh.add_box(on="box_99")
    with pytest.raises(ValueError, match="positive"):
        fresh.add_box((0, 0), size=-1)


def test_prism_faces_point_outwards():
    geom = scene.prism([[0, 0], [0.06, 0.02], [0.06, -0.02]], 0.03)
    v, f = geom.vertices.astype(float), geom.faces
    centre = v.mean(axis=0)
    for tri in f:
        a, b, c = v[tri]
        normal = np.cross(b - a, c - a)
        assert np.dot(normal, (a + b + c) / 3 - centre) > 0


# -- a student's STL gripper ------------------------------------------------------------------------
def test_attach_a_binary_stl_gripper(fresh, tmp_path):
    path = tmp_path / "gripper.stl"
    path.write_bytes(binary_stl(TETRA))
    mesh_path = fresh.attach_gripper_stl(path, transform=scene.transform(p=(0.01, 0, 0)))
    cmds = scene_commands(fresh.static_html())
    obj = objects(cmds)[mesh_path]
    assert mesh_path.startswith(f"{ROOT}/arm/f5/")
    assert obj["geometries"][0]["format"] == "stl"
    assert bytes(obj["geometries"][0]["data"].data) == path.read_bytes()
    np.testing.assert_allclose(transforms(cmds)[mesh_path][:3, 3], [0.01, 0, 0])
    vis = visibility(cmds)
    assert vis[f"{ROOT}/arm/f5/finger_l"] is False and vis[f"{ROOT}/arm/f5/palm"] is False


def test_attach_an_ascii_stl_from_bytes_in_millimetres(fresh):
    facets = "".join(
        "facet normal 0 0 1\n outer loop\n" + "".join(f"  vertex {x} {y} {z}\n" for x, y, z in tri * 1000)
        + " endloop\nendfacet\n" for tri in TETRA)
    data = f"solid g\n{facets}endsolid g\n".encode()
    with pytest.raises(ValueError, match="scale=0.001"):
        fresh.attach_gripper_stl(data)
    path = fresh.attach_gripper_stl(data, scale=0.001, hide_default_gripper=False)
    np.testing.assert_allclose(np.diag(transforms(scene_commands(fresh.static_html()))[path])[:3], 0.001)
    assert scene.stl_bounds(data)[0] == 4


def test_bad_stl_input_is_refused(fresh, tmp_path):
    with pytest.raises(FileNotFoundError, match="no STL file"):
        fresh.attach_gripper_stl(tmp_path / "missing.stl")
    with pytest.raises(ValueError, match="not an STL file"):
        fresh.attach_gripper_stl(b"\x89PNG not a mesh")
    with pytest.raises(ValueError, match="ASCII STL"):
        fresh.attach_gripper_stl(b"solid nothing\nendsolid\n")
    with pytest.raises(ValueError, match="4x4"):
        fresh.attach_gripper_stl(binary_stl(TETRA), transform=np.eye(3))


# -- a gripper in parts, and grasping ---------------------------------------------------------------
FINGER = np.array([[[0, 0, 0], [0.04, 0, 0], [0, 0.004, 0]],          # a thin wedge along +x from its hinge
                   [[0, 0, 0], [0, 0.004, 0], [0, 0, 0.01]],
                   [[0, 0, 0], [0, 0, 0.01], [0.04, 0, 0]],
                   [[0.04, 0, 0], [0, 0, 0.01], [0, 0.004, 0]]], dtype=float)


def rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_gripper_parts_turn_about_their_hinges_with_servo_6():
    from umirobot_edu.viz.gripper import GripperPart

    log = CommandLog()
    v = Viewer(sink=log)
    hinge_l, hinge_r = np.array([0.0, 0.01, 0.0]), np.array([0.0, -0.01, 0.0])
    parts = [GripperPart(binary_stl(TETRA), color=0x888888),                                     # the palm
             GripperPart(binary_stl(FINGER), transform=scene.transform(p=hinge_l), hinge_axis=(0, 0, 1),
                         hinge_point=hinge_l, turn_per_rad=0.2, drawn_at_rad=math.pi / 2),
             GripperPart(binary_stl(FINGER), transform=scene.transform(p=hinge_r), hinge_axis=(0, 0, 2),
                         hinge_point=hinge_r, turn_per_rad=-0.2, drawn_at_rad=math.pi / 2)]
    palm, left, right = v.attach_gripper(parts)
    vis = visibility(log.commands)
    assert vis[f"{ROOT}/arm/f5/finger_l"] is False and vis[f"{ROOT}/arm/f5/palm"] is False
    for g in (math.pi / 2, 0.0, -math.pi / 2):
        v.show(np.zeros(5), gripper=g)
        v.flush()  # the frame now, not when due
        tf = transforms(log.commands)
        for path, hinge, sign in ((left, hinge_l, 1), (right, hinge_r, -1)):
            angle = sign * 0.2 * (g - math.pi / 2)   # closing turns the fingers towards each other
            tip = tf[path] @ [0.04, 0, 0, 1]
            np.testing.assert_allclose(tip[:3], hinge + rot_z(angle) @ [0.04, 0, 0], atol=1e-12)
            np.testing.assert_allclose((tf[path] @ [0, 0, 0, 1])[:3], hinge, atol=1e-12)  # the hinge stays
        np.testing.assert_allclose(tf[palm], np.eye(4))                                     # fixed part
    # closed, the tips have come closer together than drawn (open)
    tf = transforms(log.commands)
    assert (tf[left] @ [0.04, 0, 0, 1])[1] < 0.01 and (tf[right] @ [0.04, 0, 0, 1])[1] > -0.01
    # an animation moves the parts too
    v.play(np.zeros((3, 5)), gripper=[math.pi / 2, 0.0, -math.pi / 2])
    tracks = log.commands[-1]["animations"]
    assert any(a["path"].endswith(left.rsplit("/", 1)[1]) for a in tracks)
    with pytest.raises(ValueError, match="hinge_axis"):
        GripperPart(binary_stl(FINGER), hinge_axis=(0, 0, 0))
    with pytest.raises(TypeError, match="GripperPart"):
        v.attach_gripper([binary_stl(FINGER)])


def _grasp_scene():
    from umirobot_edu.maths.description import GRASP_POINT_IN_FLANGE_M, TABLE_TOP_Z_M

    log = CommandLog()
    v = Viewer(sink=log)
    robot = v.robot
    q_pick, q_place = np.radians([20, 0, -20, 0, -60]), np.radians([-25, 5, -25, 0, -60])  # above the table

    def grasp_point(q):
        F = robot.frames(q)[5]
        return F[:3, :3] @ np.array(GRASP_POINT_IN_FLANGE_M) + F[:3, 3]

    r = 0.0125
    v.add_cherry_tomato(grasp_point(q_pick) - [0, 0, r], radius=r, name="tomato")
    far = grasp_point(q_pick) + [0.0, 0.0, 0.02 - r]          # 2 cm above the tomato's centre: out of reach
    v.add_cherry_tomato(far, radius=r, name="high")
    v.remove("high")
    below = grasp_point(q_place) - [0, 0, r]
    v.add_box((below[0], below[1], TABLE_TOP_Z_M), size=(0.06, 0.06, 0.005), name="plate")
    return v, log, q_pick, q_place, grasp_point, r, TABLE_TOP_Z_M


def test_grasp_closing_on_an_object_carries_it_and_opening_puts_it_on_what_is_below():
    v, log, q_pick, q_place, grasp_point, r, table = _grasp_scene()
    v.show(q_pick, gripper=1.3)
    assert v.held is None                               # open: nothing held
    v.show(q_pick, gripper=-0.5)                        # close with the tomato between the fingers
    assert v.held == "tomato" and v.grasp_events[-1].kind == "grasp"
    v.show(q_place, gripper=-0.5)                       # carried rigidly with the flange
    v.flush()
    centre = (v.object_pose("tomato") @ [0, 0, r, 1])[:3]
    np.testing.assert_allclose(centre, grasp_point(q_place), atol=1e-12)
    assert transforms(log.commands)[f"{ROOT}/scene/tomato"] == pytest.approx(v.object_pose("tomato"))
    v.show(q_place, gripper=1.3)                        # open over the plate: it rests on the plate's top
    assert v.held is None
    event = v.grasp_events[-1]
    assert event.kind == "release" and event.on == "plate"
    pos = v.object_position("tomato")
    np.testing.assert_allclose(pos[:2], grasp_point(q_place)[:2], atol=1e-12)
    assert pos[2] == pytest.approx(table + 0.005, abs=1e-12)
    np.testing.assert_allclose(v.object_pose("tomato")[:3, 2], [0, 0, 1], atol=1e-12)   # upright
    # opening again over empty table: nothing happens; closing away from any object holds nothing
    v.show(q_pick, gripper=-0.5)
    assert v.held is None and len(v.grasp_events) == 2


def test_grasp_an_object_released_over_nothing_lands_on_the_table_top():
    v, log, q_pick, q_place, grasp_point, r, table = _grasp_scene()
    v.remove("plate")
    v.show(q_pick, gripper=1.3)
    v.show(q_pick, gripper=-1.0)
    v.show(q_place, gripper=-1.0)
    v.show(q_place, gripper=0.5)
    assert v.grasp_events[-1].on is None and v.object_position("tomato")[2] == pytest.approx(table)


# -- following an arm ----------------------------------------------------------------------------------
class FakeArm:
    """Just ``read()``: what follow() needs."""

    def __init__(self):
        self.q = np.zeros(5)
        self.fail = False
        self.reads = 0

    def read(self):
        self.reads += 1
        if self.fail:
            raise ArmError("FakeArm is closed")
        return ArmState(q=self.q.copy(), gripper=0.25, potentiometers=np.zeros(6),
                        digital_inputs=np.ones(5, dtype=int), time=time.monotonic())


def test_follow_draws_the_arm_live_until_stopped(fresh):
    arm = FakeArm()
    fresh.follow(arm, rate_hz=50)
    assert fresh.following
    arm.q = np.array([0.5, 0.1, -0.2, 0.3, 0.4])
    wait_until(lambda: np.array_equal(fresh.q, arm.q), "the viewer to draw the arm's new q")
    assert fresh.gripper == 0.25
    fresh.stop_following()
    assert not fresh.following
    reads = arm.reads
    arm.q = np.zeros(5)
    assert arm.reads == reads and not np.array_equal(fresh.q, arm.q)  # stopped: the thread is gone
    fresh.follow(arm, rate_hz=50)
    arm.fail = True
    wait_until(lambda: not fresh.following, "follow() to stop on a failing read")
    assert isinstance(fresh.follow_error, ArmError)
    with pytest.raises(TypeError, match="read"):
        fresh.follow(object())
    with pytest.raises(ValueError, match="rate_hz"):
        fresh.follow(arm, rate_hz=0)


def test_following_an_arm_at_rest_sends_nothing_until_it_moves():
    log = CommandLog()
    v = Viewer(sink=log)
    try:
        arm = FakeArm()
        arm.q = np.array([0.2, 0.0, 0.0, 0.0, 0.0])
        drawn = log.sends  # the scene
        v.follow(arm, rate_hz=100)
        wait_until(lambda: log.sends > drawn, "the first reading to be drawn")
        at_rest = log.sends
        reads = arm.reads
        wait_until(lambda: arm.reads >= reads + 30, "30 more readings of the same pose")
        assert log.sends == at_rest and not v._pacer.pending, "an arm at rest was drawn again"
        arm.q = np.array([0.5, 0.1, -0.2, 0.3, 0.4])
        wait_until(lambda: log.sends == at_rest + 1, "the frame of the arm's new q")
        reads = arm.reads
        wait_until(lambda: arm.reads >= reads + 30, "30 more readings of the new pose")
        assert log.sends == at_rest + 1 and np.array_equal(v.q, arm.q)  # one frame for one move
        v.start_recording()  # a recording keeps every sample, and still sends nothing at rest
        reads = arm.reads
        wait_until(lambda: arm.reads >= reads + 10, "10 readings while recording")
        assert len(v.stop_recording()) >= 9 and log.sends == at_rest + 1
    finally:
        v.close()


# -- recording, playback, export -------------------------------------------------------------------
def test_recording_keeps_what_was_drawn(fresh):
    qs = [np.full(5, 0.1 * k) for k in range(3)]
    fresh.start_recording()
    for k, q in enumerate(qs):
        fresh.show(q, gripper=-0.1 * k)
    rec = fresh.stop_recording()
    assert len(rec) == 3 and np.all(np.diff(rec.times) >= 0) and rec.times[0] == 0
    np.testing.assert_array_equal(rec.q, qs)
    np.testing.assert_array_equal(rec.gripper, [0.0, -0.1, -0.2])
    with fresh.record() as rec2:
        fresh.show(qs[1])
    assert len(rec2) == 1
    with pytest.raises(ViewerError, match="not recording"):
        fresh.stop_recording()


def test_play_sends_an_animation_of_the_trajectory(fresh):
    robot = UMIRobot()
    Q = np.column_stack([np.linspace(0, 1, 10), np.zeros(10), np.linspace(0, -0.5, 10), np.zeros(10), np.zeros(10)])
    fresh.play(Q, fps=20)
    anim = [c for c in scene_commands(fresh.static_html()) if c["type"] == "set_animation"][-1]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    clip = clips[f"{ROOT}/arm/f5"]
    assert clip["fps"] == 20
    tracks = {t["name"]: t for t in clip["tracks"]}
    assert [k["time"] for k in tracks[".position"]["keys"]] == list(range(10))
    for k in (0, 5, 9):
        pose = robot.fkine(Q[k])
        np.testing.assert_allclose(tracks[".position"]["keys"][k]["value"], pose.translation, atol=1e-12)
        xyzw = np.array(tracks[".quaternion"]["keys"][k]["value"])
        wxyz = np.roll(xyzw, 1)
        assert min(np.linalg.norm(wxyz - pose.rotation), np.linalg.norm(wxyz + pose.rotation)) < 1e-9
    assert anim["options"] == {"play": True, "repetitions": 1}
    rec = Recording(np.array([0.0, 0.5]), Q[:2], np.array([0.0, 1.0]))
    fresh.play(rec, fps=10)
    anim = [c for c in scene_commands(fresh.static_html()) if c["type"] == "set_animation"][-1]
    keys = {a["path"]: a["clip"] for a in anim["animations"]}[f"{ROOT}/arm/f5"]["tracks"][0]["keys"]
    assert [k["time"] for k in keys] == [0.0, 5.0]
    with pytest.raises(ValueError, match="shape"):
        fresh.play(np.zeros((3, 4)))


ALLOWED_URLS = ("http://www.w3.org/",)  # XML namespace names inside three.js, never fetched


def test_static_html_is_self_contained(viewer, tmp_path):
    page = viewer.static_html()
    assert "WebGLRenderer" in page and "new MeshCat.Viewer" in page and len(page) > 800_000
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)\s*=", page, re.I)
    urls = set(re.findall(r"(?:https?:)?//[A-Za-z0-9.-]+\.[a-z]{2,}[^\s\"'<>)]*", page))
    fetched = {u for u in urls if u.startswith(("http", "//")) and not u.startswith(ALLOWED_URLS)}
    # what remains are licence comments and docs links, never inside a loader call
    for u in fetched:
        for m in re.finditer(re.escape(u), page):
            before = page[max(0, m.start() - 40): m.start()]
            assert not re.search(r"(fetch|import|load|open|src|href|url)\s*\(?\s*[\"'`]?$", before), (u, before)
    out = viewer.save_html(tmp_path / "arm.html")
    assert out.read_text(encoding="utf-8") == viewer.static_html()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        viewer.save_html(out)
    viewer.save_html(out, overwrite=True)


# -- notebook modes ---------------------------------------------------------------------------------
def test_mode_detection(monkeypatch):
    for var in ("UMIROBOT_VIEWER_MODE", "JUPYTERHUB_SERVICE_PREFIX", "COLAB_RELEASE_TAG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.delitem(sys.modules, "google.colab", raising=False)
    assert detect_mode() == "local"
    monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/ada/")
    monkeypatch.setattr(notebook.importlib.util, "find_spec", lambda name: object() if name == "jupyter_server_proxy" else None)
    assert detect_mode() == "proxy"
    monkeypatch.setattr(notebook.importlib.util, "find_spec", lambda name: None)
    assert detect_mode() == "static"
    monkeypatch.delenv("JUPYTERHUB_SERVICE_PREFIX")
    monkeypatch.setenv("COLAB_RELEASE_TAG", "release-colab")
    assert detect_mode() == "static"
    monkeypatch.setenv("UMIROBOT_VIEWER_MODE", "local")
    assert detect_mode() == "local"
    with pytest.raises(ValueError, match="mode"):
        detect_mode("remote")


def test_local_display_is_a_live_iframe_and_tells_the_mode_once(viewer):
    viewer._notebook.told_mode = False
    first = viewer._repr_html_()
    assert f'src="{viewer.web_url}"' in first and "live (local server" in first
    assert "live" not in viewer._repr_html_().split("</iframe>")[1]


def test_proxy_url_goes_through_the_hub(monkeypatch):
    monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/ada/")
    with Viewer(new_server=True, mode="proxy") as v:
        assert v.url == f"/user/ada/proxy/{v.sink.port}/viewer/"
        assert 'src="/user/ada/proxy/' in v._repr_html_()


def test_static_mode_embeds_the_scene_and_refreshes(monkeypatch):
    updates = []

    class Handle:
        def update(self, obj):
            updates.append(obj.data)

    import IPython.display

    monkeypatch.setattr(IPython.display, "display", lambda obj, display_id=None: Handle())
    with Viewer(new_server=True, mode="static") as v:
        assert v.url is None
        page = v._repr_html_()
        assert "srcdoc=" in page and "static snapshot" in page and "viewer.refresh()" in page
        assert "&lt;script&gt;" in page or "&lt;script" in page  # the page is escaped into the attribute
        # nothing returned: a cell ending in viewer.display() shows no '<DisplayHandle ...>' (issue 30)
        assert v.display() is None
        v.show([0.5, 0, 0, 0, 0])
        v.refresh()
        assert len(updates) == 1 and "srcdoc=" in updates[0]
        assert updates[0] != page


def test_a_private_server_stops_when_its_viewer_is_collected():
    import gc

    v = Viewer(new_server=True)
    pid = v.server_pid
    del v
    gc.collect()
    wait_until(lambda: not process_running(pid), "the private server to stop")


def test_only_five_joint_arms_are_drawn():
    from umirobot_edu.maths.dh import DHTable, SerialManipulator

    three = SerialManipulator(DHTable(theta=(0, 0, 0), d=(0.1, 0, 0), a=(0, 0.1, 0.1), alpha=(1.5, 0, 0),
                                      q_min=(-1,) * 3, q_max=(1,) * 3))
    with pytest.raises(ValueError, match="5-joint"):
        Viewer(three)


def test_the_paper_table_is_drawn_too():
    with Viewer(UMIRobot.paper(), new_server=True) as v:
        q = np.array([0.2, 0.1, 0.3, 0.4, 0.5])
        v.show(q)
        tf = transforms(scene_commands(v.static_html()))
        np.testing.assert_allclose(tf[f"{ROOT}/arm/f5"], UMIRobot.paper().fkine(q).as_matrix(), atol=F32)


# -- the command sink ------------------------------------------------------------------------------
def test_commands_are_meshcats_own_with_its_wire_format():
    # the reference is meshcat's documented format: matrices column-major, paths "/a/b"
    T = np.arange(16, dtype=float).reshape(4, 4)
    lowered = drawing.set_transform(f"{ROOT}/arm/f1", T).lower()
    assert lowered == {"type": "set_transform", "path": f"{ROOT}/arm/f1", "matrix": T.T.ravel().tolist()}
    assert drawing.set_property("/Axes", "visible", False).lower() == {
        "type": "set_property", "path": "/Axes", "property": "visible", "value": False}
    assert drawing.delete(ROOT).lower() == {"type": "delete", "path": ROOT}
    obj = drawing.set_object("/x/y", drawing.mesh(drawing.g.Box([1, 2, 3]), 0x123456)).lower()
    assert obj["type"] == "set_object" and obj["path"] == "/x/y"
    assert obj["object"]["geometries"][0]["type"] == "BoxGeometry"
    assert obj["object"]["materials"][0]["color"] == 0x123456


def test_a_viewer_draws_into_any_sink_without_a_server():
    robot = UMIRobot()
    log = CommandLog()
    q = np.array([0.3, -0.2, 0.5, 0.1, -0.4])
    with Viewer(sink=log) as v:
        start = len(log.commands)
        v.show(q, gripper=0.1)
        v.flush()
        assert log.sends == 2  # the set-up, then one send per frame
        frame = log.commands[start:]
        np.testing.assert_allclose(transforms(frame)[f"{ROOT}/arm/f5"], robot.fkine(q).as_matrix(), atol=1e-12)
        assert {c["path"] for c in frame} == {f"{ROOT}/arm/f{i}" for i in range(1, 6)} | {
            f"{ROOT}/arm/f5/finger_l", f"{ROOT}/arm/f5/finger_r"}
        v.add_table()
        assert f"{ROOT}/scene/table/top" in objects(log.commands)
        for attr in ("web_url", "url"):
            with pytest.raises(ViewerError, match="no live page"):
                getattr(v, attr)
        with pytest.raises(ViewerError, match="no copy of the scene"):
            v.static_html()
        assert "sink=CommandLog" in repr(v)
    assert log.closed
    with pytest.raises(ViewerError, match="closed"):
        log.send([drawing.delete(ROOT)])


def test_the_sink_argument_is_checked():
    with pytest.raises(TypeError, match="CommandSink"):
        Viewer(sink=[])
    with pytest.raises(ValueError, match="not both"):
        Viewer(sink=CommandLog(), new_server=True)
    with pytest.raises(ValueError, match="max_commands"):
        CommandLog(max_commands=0)


def test_a_minimal_sink_needs_only_send_and_close():
    class Counting(CommandSink):
        def __init__(self):
            self.batches = []

        def send(self, commands):
            self.batches.append([c.lower()["type"] for c in commands])

        def close(self):
            self.batches.append("closed")

    sink = Counting()
    v = Viewer(sink=sink)
    v.show(np.full(5, 0.1))
    v.flush()
    v.close()
    assert sink.batches[-2] == ["set_transform"] * 7 and sink.batches[-1] == "closed"


def test_save_html_writes_in_one_step_and_refuses_a_directory(viewer, tmp_path, monkeypatch):
    from umirobot_edu.viz import export

    calls = []
    real = export.write_atomic
    monkeypatch.setattr(export, "write_atomic", lambda p, data: calls.append(p) or real(p, data))
    out = viewer.save_html(tmp_path / "sub" / "arm.html")
    assert calls == [out] and "<!DOCTYPE html>" in out.read_text(encoding="utf-8")
    assert not [p for p in out.parent.iterdir() if p.name != "arm.html"]  # no temporary file left
    with pytest.raises(IsADirectoryError, match="directory"):
        viewer.save_html(tmp_path)


# -- drawing at the display's rate: counts per simulated second, never times ----------------------
class SimClock:
    """A clock that moves only when told: the frame pacer's seam (no thread, frames go out when due)."""

    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Frames(CommandSink):
    """Counts messages: every send is one message on a transport; a frame is a send_frame."""

    def __init__(self):
        self.messages, self.frames = 0, []

    def send(self, commands):
        self.messages += 1

    def send_frame(self, transforms, commands=()):
        self.messages += 1
        self.frames.append(([p for p, _ in transforms], [c.lower()["type"] for c in commands]))

    def close(self):
        pass


def moving(k: int) -> np.ndarray:
    t = k / 84
    return np.array([0.8 * math.sin(t), 0.3 * math.sin(2 * t), 0.5 * math.cos(t), 0.4 * math.sin(3 * t), 0.2])


def test_a_loop_at_84_hz_sends_at_most_max_fps_frames_a_simulated_second_one_message_each():
    clock, sink = SimClock(), Frames()
    v = Viewer(sink=sink, clock=clock, max_fps=30)
    first = sink.messages  # the scene
    seconds = 10
    for k in range(84 * seconds):  # lecture 12's rate, for 10 simulated seconds
        clock.t += 1 / 84
        v.show(moving(k), gripper=0.3 * math.sin(k / 50))
    frames = sink.messages - first
    assert frames == len(sink.frames) == v.frames_sent  # one message per frame, never one per node
    assert frames <= 30 * seconds + 1, frames
    assert frames >= 0.8 * 28 * seconds, frames  # 84 / 3: every third step is due
    # the trailing frame: the last pose reaches the view when it is due, though show() is not called again
    clock.t += 1 / 30
    v.poll_frame()
    last = sink.frames[-1][0]
    assert f"{ROOT}/arm/f5" in last and np.array_equal(v.q, moving(84 * seconds - 1))
    # at rest: the same pose again and again, and time passing, send nothing
    sent = sink.messages
    for _ in range(300):
        clock.t += 1 / 84
        v.show(moving(84 * seconds - 1))
        v.poll_frame()
    assert sink.messages == sent and not v._pacer.pending
    v.close()


def test_a_recording_keeps_every_sample_while_frames_are_paced():
    clock, sink = SimClock(), Frames()
    v = Viewer(sink=sink, clock=clock, max_fps=10)
    v.start_recording()
    for k in range(84):
        clock.t += 1 / 84
        v.show(moving(k))
    rec = v.stop_recording()
    assert len(rec) == 84 and np.allclose(rec.q[-1], moving(83))
    assert len(sink.frames) <= 10 + 1


def test_only_what_changed_is_sent_and_the_trail_is_one_command_per_frame():
    clock, sink = SimClock(), Frames()
    v = Viewer(sink=sink, clock=clock, trail=True)
    q = np.array([0.0, 0.3, 0.2, 0.0, 0.0])
    v.show(q)  # due at once: the first frame
    clock.t += 1.0
    v.show(q + [0, 0, 0, 0.5, 0])  # only q3 (frame 4 on) moves
    assert sink.frames[-1][0] == [f"{ROOT}/arm/f4", f"{ROOT}/arm/f5"]
    for k in range(20):  # 20 samples within one frame period: one frame, one trail line with every point
        v.show(q + [0.01 * k, 0, 0, 0.5, 0])
    clock.t += 1.0
    v.poll_frame()
    assert sink.frames[-1][1] == ["set_object"] and len(v._trail) >= 20  # every sample's point, 1 line


@pytest.mark.parametrize("bad", [0, -5, float("nan"), float("inf"), 1e9, "fast", None])
def test_max_fps_must_be_a_sensible_rate(bad):
    with pytest.raises(ValueError, match="max_fps"):
        Viewer(sink=CommandLog(), max_fps=bad)


def test_a_transport_that_never_delivers_keeps_no_queue_and_show_never_waits():
    import threading
    import tracemalloc

    class Stalled(CommandSink):
        """A reader that never reads: send_frame blocks until released."""

        def __init__(self):
            self.release, self.entered = threading.Event(), threading.Event()
            self.frames = []

        def send(self, commands):
            pass

        def send_frame(self, transforms, commands=()):
            self.entered.set()
            self.release.wait()
            self.frames.append(dict(transforms))

        def close(self):
            self.release.set()

    sink = Stalled()
    v = Viewer(sink=sink)  # the real clock: a thread sends the frames
    v.show(moving(0))
    wait_until(sink.entered.is_set, "the first frame to be stuck in the transport")
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for k in range(1, 5001):  # a minute of an 84 Hz loop against a stalled transport
        v.show(moving(k))
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert grown < 200_000, f"{grown} bytes kept for 5000 poses: frames were queued"
    assert sink.frames == [] and v._pacer.pending  # one pending change, not 5000
    sink.release.set()
    wait_until(lambda: len(sink.frames) >= 2, "the latest pose once the transport moves again")
    wait_until(lambda: not v._pacer.pending, "nothing left to send")
    expected = UMIRobot().frames(moving(5000))[5]
    np.testing.assert_allclose(sink.frames[-1][f"{ROOT}/arm/f5"], expected, atol=1e-12)
    assert len(sink.frames) == 2  # the stuck one and one with everything since
    v.close()


def test_the_frame_thread_wakes_once_per_frame_not_once_per_show():
    """84 shows a second and 30 frames: the thread sleeps until a frame is due, a show does not wake it (issue 27)."""
    import threading

    from umirobot_edu.viz.pacing import FramePacer

    pacer = FramePacer(lambda: True, max_fps=0.01)  # the real clock and its thread; a frame at most every 100 s
    woken = []  # the frame thread's waits that a notify ended (the others time out)
    plain_wait = pacer._cond.wait

    def counted_wait(timeout=None):
        notified = plain_wait(timeout)
        if notified and threading.current_thread().name == "umirobot-viewer-frames":
            woken.append(timeout)
        return notified

    pacer._cond.wait = counted_wait
    pacer.mark()
    wait_until(lambda: pacer.frames_sent == 1, "the first frame")
    for _ in range(50):  # a loop's shows while the next frame is not due: each only notes the change
        pacer.mark()
        time.sleep(0.002)  # room for a thread that is woken by every mark to wake
    assert pacer.frames_sent == 1 and pacer.pending  # the 50 changes wait for one frame
    assert not woken, f"the frame thread was woken {len(woken)} times by 50 shows between two frames"
    pacer.stop()


def test_a_flush_after_the_thread_failed_a_frame_sends_it_again_or_finds_the_error():
    """The frame thread fails a frame while the student flushes: flush() never finds nothing to do and no error.

    Before, the thread stopped counting the frame as claimed and only then reported the error: a flush in
    between found nothing pending, nothing claimed and no error, and a dead server passed unnoticed.
    """
    import threading

    from umirobot_edu.viz.pacing import FramePacer

    in_thread, reporting, release = threading.Event(), threading.Event(), threading.Event()
    reported = []

    def send():
        if threading.current_thread().name == "umirobot-viewer-frames":
            in_thread.set()
            raise ViewerError("the meshcat server exited (code -9)")
        return True  # the flush's own delivery

    def on_error(exc):
        reporting.set()
        release.wait(DEADLINE_S)  # hold the thread between its failure and the end of its report
        reported.append(exc)

    pacer = FramePacer(send, max_fps=0.01, on_error=on_error)
    pacer.mark()
    wait_until(reporting.is_set, "the frame thread to fail and start reporting")
    assert in_thread.is_set()
    try:
        assert pacer.flush() or reported, "flush() saw no frame to send and no error while the thread had failed"
    finally:
        release.set()
        pacer.stop()


def test_the_frame_format_round_trips_and_refuses_malformed_bytes():
    from umirobot_edu.viz import frames

    book = frames.FrameBook()
    T = [scene.transform(p=(0.1, 0.2, 0.3)), np.diag([1.0, -1.0, -1.0, 1.0])]
    data = book.encode([("/a/b", T[0]), ("/a/c", T[1])], [b"\x81\xa1x\x01"])
    f = frames.decode(data)
    assert f.names == {0: "/a/b", 1: "/a/c"} and f.ids.tolist() == [0, 1] and f.commands == [b"\x81\xa1x\x01"]
    np.testing.assert_allclose(f.matrices[0].reshape(4, 4).T, T[0], atol=1e-7)  # column-major, like meshcat
    again = frames.decode(book.encode([("/a/b", T[1])]))
    assert again.names == {} and again.ids.tolist() == [0]  # a name crosses once
    full = frames.decode(book.full())
    assert full.names == {0: "/a/b", 1: "/a/c"} and np.allclose(full.matrices[0].reshape(4, 4).T, T[1])
    assert len(data) == 16 + 2 * (8 + 4) + 2 * (4 + 64) + 4 + 4
    nan = bytearray(data)
    nan[16 + 24 + 8: 16 + 24 + 12] = struct.pack("<f", float("nan"))
    for bad, match in [(b"XXXX" + data[4:], "magic"), (data[:-3], "truncated|after"), (data[:10], "shorter"),
                       (data + b"\0" * 4, "after"), (bytes(nan), "finite"),
                       (b"UMF1" + struct.pack("<III", 0, 10**6, 0), "implausible"),
                       (b"UMF1" + b"\0" * (frames.MAX_FRAME_BYTES), "limit")]:
        with pytest.raises(frames.FrameError, match=match):
            frames.decode(bad)
    with pytest.raises(frames.FrameError, match="no frame named"):
        frames.FrameBook().record(frames.decode(frames.encode({}, [7], np.eye(4)[None])))  # id 7 never named


def test_the_server_sends_one_websocket_message_per_frame_and_drops_frames_for_a_browser_that_never_reads():
    import socket as socket_module

    import websocket

    with Viewer(new_server=True, mode="local", trail=True, trail_length=500) as v:
        ws_url = f"ws://127.0.0.1:{v.sink.port}/"
        stalled = websocket.create_connection(ws_url, timeout=10,
                                              sockopt=[(socket_module.SOL_SOCKET, socket_module.SO_RCVBUF, 4096)])
        wait_until(lambda: v.n_browsers() == 1, "the stalled browser to connect")
        for k in range(600):  # each frame carries the trail's line: several kB
            v.show(moving(7 * k))
            v.flush()
        stats = v.sink.stats()
        assert stats["frames_in"] >= 600 and stats["frames_dropped"] > 0, stats
        assert stats["frames_out"] + stats["frames_dropped"] == stats["frames_in"], stats
        # a malformed frame is refused with a message; the view keeps working
        with pytest.raises(ViewerError, match="malformed"):
            v.sink.request([b"frame", b"UMF1garbage"])
        # a browser that reads: the scene, then one frame with every moving node at its latest matrix
        reader = websocket.create_connection(ws_url, timeout=10)
        reader.send("not what a viewer page sends")  # logged and dropped by the server
        wait_until(lambda: v.n_browsers() == 2, "the reading browser to connect")
        v.show(moving(0))
        v.flush()
        got = []
        from umirobot_edu.viz import frames

        while True:
            msg = reader.recv()
            if isinstance(msg, bytes) and msg[:4] == frames.MAGIC:
                got.append(frames.decode(msg))
                if len(got) == 2:
                    break
        full, live = got
        names = dict(full.names)
        assert f"{ROOT}/arm/f5" in names.values() and len(full.ids) >= 7
        f5 = {names[i]: m for i, m in zip(live.ids.tolist(), live.matrices)}[f"{ROOT}/arm/f5"]
        np.testing.assert_allclose(f5.reshape(4, 4).T, UMIRobot().frames(moving(0))[5], atol=F32)
        reader.close()
        stalled.close()


@pytest.mark.parametrize("robot", [UMIRobot(), UMIRobot.paper()], ids=["code-table", "paper-table"])
def test_the_viewers_flange_is_the_robots_own(robot):
    """The viewer's two sources of the flange pose (fkine per sample for grasps and the trail, frames per
    frame for drawing) agree, on both DH tables."""
    for q in np.random.default_rng(1).uniform(-1.5, 1.5, (100, 5)):
        np.testing.assert_allclose(robot.fkine(q).as_matrix(), robot.frames(q)[5], atol=1e-12)