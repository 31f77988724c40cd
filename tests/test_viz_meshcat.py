"""The meshcat 3-D view: geom conversion, a real server, live updates, animation, HTML export,
shutdown, loopback-only listening, and what Chromium draws of the live viewer and a saved page."""

import base64
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import psutil
import pytest
import umsgpack
from browser import chromium, meshcat_canvas, needs_chromium, scene_share, wait_for_scene

from steerlab import sim
from steerlab.viz import MeshcatViewer, close_all
from steerlab.viz.mujoco_geoms import INFINITE_PLANE_EXTENT, rgba_to_color, visible_geoms

EVERY_GEOM_XML = """
<mujoco model="every_geom">
  <asset>
    <mesh name="tetra" vertex="0 0 0  0.05 0 0  0 0.05 0  0 0 0.05"/>
    <hfield name="bumps" nrow="3" ncol="4" size="0.1 0.1 0.02 0.01"
            elevation="0 1 0 1  1 0 1 0  0 1 0 1"/>
    <material name="red" rgba="0.9 0.1 0.1 1"/>
  </asset>
  <worldbody>
    <camera name="overhead" pos="0.1 0 1.0" xyaxes="0 -1 0 1 0 0" fovy="50"/>
    <geom name="floor" type="plane" size="0.5 0.4 0.01" rgba="0.8 0.8 0.8 1"/>
    <geom name="endless" type="plane" size="0 0 0.01" pos="0 0 -1"/>
    <geom name="terrain" type="hfield" hfield="bumps" pos="-0.3 0 0"/>
    <geom name="collision_only" type="box" size="0.3 0.3 0.3" group="3"/>
    <geom name="invisible" type="sphere" size="0.1" rgba="1 1 1 0"/>
    <body name="box_body" pos="0 0 0.2">
      <freejoint/>
      <geom name="box" type="box" size="0.05 0.04 0.03" rgba="0 0 1 1"/>
      <geom name="ghost" type="sphere" size="0.02" pos="0 0 0.05" rgba="0 1 0 0.5"/>
    </body>
    <body name="arm" pos="0.2 0 0.1">
      <joint name="hinge" type="hinge" axis="0 0 1"/>
      <geom name="capsule" type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
      <geom name="cylinder" type="cylinder" size="0.02 0.03" pos="0.1 0 0" material="red"/>
      <geom name="ellipsoid" type="ellipsoid" size="0.03 0.02 0.01" pos="0 0.1 0"/>
      <geom name="tetra" type="mesh" mesh="tetra" pos="0 -0.1 0"/>
    </body>
    <body name="marker" mocap="true" pos="0 0.3 0">
      <geom name="marker" type="box" size="0.01 0.01 0.01" rgba="1 1 0 1"/>
    </body>
  </worldbody>
</mujoco>
"""

DRAWN = {
    "floor",
    "endless",
    "terrain",
    "box",
    "ghost",
    "capsule",
    "cylinder",
    "ellipsoid",
    "tetra",
    "marker",
}


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(EVERY_GEOM_XML)


def scene_commands(html: str) -> list[dict]:
    """Decode the msgpack commands a meshcat static page replays."""
    blobs = re.findall(r"base64,([A-Za-z0-9+/=]+)\"", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def port_is_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def ports(viewer) -> tuple[int, int]:
    zmq = int(viewer.server.zmq_url.rsplit(":", 1)[1])
    web = int(re.search(r":(\d+)/static/", viewer.url).group(1))
    return zmq, web


def running(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie (orphans may wait unreaped in containers)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def wait_until(condition, timeout_s=10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


# ----- geom conversion (no server) ---------------------------------------------------


def test_geoms_are_mapped_by_type_and_groups_filter(model):
    specs = {s.name: s for s in visible_geoms(model)}
    assert set(specs) == DRAWN
    lowered = {name: [geo.lower({})["type"] for _, geo in s.parts] for name, s in specs.items()}
    assert lowered["box"] == ["BoxGeometry"]
    assert lowered["ghost"] == lowered["ellipsoid"] == ["SphereGeometry"]
    assert lowered["cylinder"] == ["CylinderGeometry"]
    assert lowered["capsule"] == ["CylinderGeometry", "SphereGeometry", "SphereGeometry"]
    assert lowered["floor"] == ["BoxGeometry"]
    assert lowered["tetra"] == lowered["terrain"] == ["BufferGeometry"]
    with_collision = {s.name for s in visible_geoms(model, groups=(0, 3))}
    assert "collision_only" in with_collision
    with pytest.raises(ValueError, match="groups"):
        visible_geoms(model, groups=(7,))


def test_shapes_keep_mujoco_sizes_and_axes(model):
    specs = {s.name: s for s in visible_geoms(model)}
    cyl = specs["cylinder"].parts[0][1]
    assert cyl.lower({})["height"] == pytest.approx(0.06) and cyl.lower({})[
        "radiusTop"
    ] == pytest.approx(0.02)
    # three.js cylinders run along y; the intrinsic transform must carry y onto MuJoCo's z
    np.testing.assert_allclose(cyl.intrinsic_transform()[:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    _, top, bottom = (geo for _, geo in specs["capsule"].parts)
    assert top.intrinsic_transform()[2, 3] == pytest.approx(0.05)
    assert bottom.intrinsic_transform()[2, 3] == pytest.approx(-0.05)
    np.testing.assert_allclose(
        np.diag(specs["ellipsoid"].parts[0][1].intrinsic_transform())[:3], [0.03, 0.02, 0.01]
    )
    floor = specs["floor"].parts[0][1]
    assert [floor.lower({})[k] for k in ("width", "height")] == pytest.approx([1.0, 0.8])
    top_face = floor.intrinsic_transform()[2, 3] + floor.lower({})["depth"] / 2
    assert top_face == pytest.approx(0.0)
    assert specs["endless"].parts[0][1].lower({})["width"] == pytest.approx(INFINITE_PLANE_EXTENT)
    mesh = specs["tetra"].parts[0][1]
    assert mesh.vertices.shape == (4, 3) and mesh.faces.shape == (4, 3)
    terrain = specs["terrain"].parts[0][1]
    assert terrain.vertices.shape == (12, 3) and terrain.faces.shape == (12, 3)
    assert terrain.vertices[:, 2].max() == pytest.approx(0.02)
    np.testing.assert_allclose(specs["cylinder"].local[:3, 3], [0.1, 0, 0])


def test_colours_follow_rgba_and_materials(model):
    specs = {s.name: s for s in visible_geoms(model)}
    assert (specs["box"].color, specs["box"].opacity) == (0x0000FF, 1.0)
    assert (
        specs["ghost"].opacity == pytest.approx(0.5)
        and specs["ghost"].material().lower({})["transparent"]
    )
    assert (
        specs["cylinder"].color
        == rgba_to_color(model.mat_rgba[0])[0]
        != specs["capsule"].color
        == 0x808080
    )
    assert rgba_to_color([0.9, 0.1, 0.1, 1]) == (0xE61A1A, 1.0)
    assert rgba_to_color([1, 0.5, 0, 0.25]) == (0xFF8000, 0.25)


# ----- a real server -----------------------------------------------------------------


@pytest.fixture(scope="module")
def viewer(model):
    v = MeshcatViewer(model)
    yield v
    v.close()


def test_server_starts_lazily_and_updates_only_moved_bodies(model, viewer):
    assert viewer.server is None
    assert re.fullmatch(r"http://127\.0\.0\.1:\d+/static/", viewer.url)
    assert viewer.server.alive
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    assert viewer.update(data) == 0  # the scene was built at this pose
    data.qpos[7] = 0.5  # the hinge: only the arm moves
    mujoco.mj_kinematics(model, data)
    assert viewer.update(data) == 1
    data.qpos[:3] += 0.1
    mujoco.mj_kinematics(model, data)
    assert viewer.update(data) == 1
    assert viewer.update(data) == 0


def test_animation_and_static_html_hold_the_scene(model, viewer, tmp_path):
    frames = np.repeat(model.qpos0[None], 12, axis=0)
    frames[:, 7] = np.linspace(0, np.pi, 12)
    assert viewer.record(frames, fps=5) == 12
    html = viewer.static_html()
    commands = scene_commands(html)
    objects = [c for c in commands if c["type"] == "set_object"]
    geometry_types = sorted(geo["type"] for c in objects for geo in c["object"]["geometries"])
    parts = sum(len(s.parts) for s in viewer.geoms)
    assert len(objects) == parts == 12
    assert (
        geometry_types.count("BufferGeometry") == 2
        and geometry_types.count("CylinderGeometry") == 2
    )
    assert any(c["path"].endswith("/bodies/arm/tetra/shape") for c in objects)
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(clips) == {f"/meshcat/steerlab/bodies/{b}" for b in ("box_body", "arm", "marker")}
    arm = clips["/meshcat/steerlab/bodies/arm"]
    assert arm["fps"] == 5
    quats = {t["name"]: t["keys"] for t in arm["tracks"]}[".quaternion"]
    assert len(quats) == 12 and quats[-1]["time"] == 11
    np.testing.assert_allclose(
        np.abs(quats[-1]["value"]), [0, 0, 1, 0], atol=1e-6
    )  # xyzw: pi about z
    camera = [c for c in commands if c["type"] == "set_property" and c["path"].endswith("<object>")]
    assert {c["property"] for c in camera} == {"position", "fov"}
    path = viewer.save_html(tmp_path / "out" / "scene.html")
    assert path.read_text(encoding="utf-8") == html
    assert [p.name for p in path.parent.iterdir()] == ["scene.html"]  # no temp file left behind


def test_recording_context_and_camera(model, viewer):
    data = mujoco.MjData(model)
    with viewer.recording(fps=10) as rec:
        for angle in (0.0, 0.3, 0.6):
            data.qpos[7] = angle
            mujoco.mj_kinematics(model, data)
            rec.add(data)
    assert len(rec.frames) == 3 and set(rec.frames[0]) == set(viewer.moving_bodies)
    viewer.set_camera([1.0, 0.5, 0.6], target=[0.1, 0.0, 0.1])
    position, target = viewer.camera
    np.testing.assert_allclose(position, [1.0, 0.5, 0.6])
    html_cmds = scene_commands(viewer.static_html())
    roots = [
        c for c in html_cmds if c["type"] == "set_transform" and c["path"] == "/meshcat/steerlab"
    ]
    np.testing.assert_allclose(roots[-1]["matrix"][12:15], [-0.1, 0.0, -0.1])
    cam = [
        c["value"] for c in html_cmds if c["type"] == "set_property" and c["property"] == "position"
    ]
    np.testing.assert_allclose(cam[-1], [0.9, 0.5, -0.5])  # (x, z, -y) relative to the target
    assert "iframe" in viewer.show(height=300).data
    viewer.view_from("overhead")
    position, target = viewer.camera
    np.testing.assert_allclose(position, [0.1, 0, 1.0], atol=1e-9)
    np.testing.assert_allclose(
        target, [0.1, 0, 0.1], atol=1e-9
    )  # straight down, level with the old target
    fov = [c["value"] for c in scene_commands(viewer.static_html()) if c.get("property") == "fov"]
    assert fov[-1] == pytest.approx(50)
    with pytest.raises(ValueError, match="overhead"):
        viewer.view_from("policy_cam")


def test_recorded_mocap_bodies_keep_the_constructor_pose(model):
    data = mujoco.MjData(model)
    data.mocap_pos[0] = [0.4, -0.2, 0.05]
    mujoco.mj_kinematics(model, data)
    with MeshcatViewer(model, data) as v:
        v.record(np.repeat(model.qpos0[None], 2, axis=0))
        (anim,) = [c for c in scene_commands(v.static_html()) if c["type"] == "set_animation"]
    clip = next(a["clip"] for a in anim["animations"] if a["path"].endswith("/marker"))
    positions = next(t["keys"] for t in clip["tracks"] if t["name"] == ".position")
    np.testing.assert_allclose([k["value"] for k in positions], [[0.4, -0.2, 0.05]] * 2)


def test_poses_come_from_the_viewers_own_kinematics(model):
    """A data whose kinematics never ran (xpos / xmat all zero) is drawn at its qpos."""
    stale = mujoco.MjData(model)
    stale.qpos[7] = 0.5
    stale.mocap_pos[0] = [0.4, -0.2, 0.05]
    assert not stale.xmat.any()
    posed = mujoco.MjData(model)
    posed.qpos[:], posed.mocap_pos[:] = stale.qpos, stale.mocap_pos
    mujoco.mj_kinematics(model, posed)
    with MeshcatViewer(model, stale) as v:
        transforms = v.body_transforms(stale)
        initial = {
            c["path"].rsplit("/", 1)[1]: np.reshape(c["matrix"], (4, 4)).T
            for c in scene_commands(v.static_html())
            if c["type"] == "set_transform"
            and "/bodies/" in c["path"]
            and c["path"].count("/") == 4
        }
    for b, T in transforms.items():
        np.testing.assert_allclose(T[:3, :3], posed.xmat[b].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], posed.xpos[b], atol=1e-12)
    assert set(initial) == {"world", "box_body", "arm", "marker"}
    for name, T in initial.items():
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0), name  # never a zero-scale body
    np.testing.assert_allclose(initial["arm"][:3, :3], posed.body("arm").xmat.reshape(3, 3))
    np.testing.assert_allclose(initial["marker"][:3, 3], [0.4, -0.2, 0.05])


def test_bad_input_raises_clear_errors(model, viewer):
    other = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='1'/></worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match="model"):
        MeshcatViewer("scene.xml")
    with pytest.raises(ValueError, match="data"):
        viewer.update(mujoco.MjData(other))
    broken = mujoco.MjData(model)
    broken.qpos[7] = np.inf
    with pytest.raises(ValueError, match="qpos holds NaN or inf"):
        viewer.update(broken)
    with pytest.raises(ValueError, match="qpos holds NaN or inf"):
        MeshcatViewer(model, broken)
    with pytest.raises(ValueError, match="nq=8"):
        viewer.body_transforms(np.zeros(15))
    with pytest.raises(ValueError, match="qpos_frames"):
        viewer.record(np.zeros((3, model.nq + 1)))
    frames = np.repeat(model.qpos0[None], 3, axis=0)
    frames[1, 0] = np.nan
    with pytest.raises(ValueError, match="frame 1"):
        viewer.record(frames)
    with pytest.raises(ValueError, match="position"):
        viewer.set_camera([1, 2])
    with pytest.raises(ValueError, match="fps"):
        viewer.recording(fps=0)
    with pytest.raises(ValueError, match="height"):
        viewer.show(height=0)


def test_close_kills_the_server_and_frees_its_ports(model):
    with MeshcatViewer(model) as v:
        assert v.url  # starts the server
        proc = v.server.proc
        zmq_port, web_port = ports(v)
        assert not port_is_free(web_port)
    assert proc.poll() is not None and v.server is None
    assert port_is_free(zmq_port) and port_is_free(web_port)
    v.close()  # a second close is harmless
    assert v.url and v.server.alive  # using it again starts a fresh server ...
    v.close()
    assert v.server is None  # ... which closes the same way
    a, b = MeshcatViewer(model), MeshcatViewer(model)
    assert a.url and b.url
    procs = [a.server.proc, b.server.proc]
    assert close_all() >= 2
    assert all(p.poll() is not None for p in procs)


def test_the_server_listens_on_loopback_only(model):
    """Every listening socket of the server process (ZMQ, HTTP, WebSocket) is on loopback."""
    with MeshcatViewer(model) as v:
        assert v.url  # starts the server
        zmq_port, web_port = ports(v)
        listening = [
            c
            for c in psutil.Process(v.server.proc.pid).net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN
        ]
    found = {(c.laddr.ip, c.laddr.port) for c in listening}
    assert {zmq_port, web_port} <= {port for _, port in found}, found
    exposed = sorted(f"{ip}:{port}" for ip, port in found if ip not in ("127.0.0.1", "::1"))
    assert not exposed, f"the meshcat server listens beyond loopback on {exposed}"


def test_server_dies_with_a_killed_parent(model):
    """nbval kills kernels without atexit: the server must notice its parent is gone."""
    script = textwrap.dedent(f"""
        import mujoco, sys, time
        from steerlab.viz import MeshcatViewer
        v = MeshcatViewer(mujoco.MjModel.from_xml_string({EVERY_GEOM_XML!r}))
        print(v.server.proc.pid if v.url else "", v.url, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pid, url = parent.stdout.readline().split()
        web_port = int(re.search(r":(\d+)/static/", url).group(1))
        assert running(int(pid))
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    assert wait_until(lambda: not running(int(pid))), "the orphaned meshcat server is still running"
    assert wait_until(lambda: port_is_free(web_port))


def test_a_forked_child_leaves_the_parents_server_alone(model):
    with MeshcatViewer(model) as v:
        assert v.url  # starts the server
        pid = os.fork()
        if pid == 0:  # the child drops its copy of the viewer, as garbage collection would
            v.close()
            os._exit(0)
        os.waitpid(pid, 0)
        assert v.server.alive


# ----- what a browser draws ------------------------------------------------------------


def replay_of_a_never_reset_env() -> tuple[MeshcatViewer, sim.SteerEnv]:
    """Notebook 01's replay: a viewer built on a ``SteerEnv`` that was never reset (its
    ``xpos`` / ``xmat`` are zeros), animating ``qpos`` frames recorded elsewhere."""
    task, layout = sim.sample_task("put", np.random.default_rng(3))
    source = sim.SteerEnv(task, render=False)
    source.reset(seed=3, options={"layout": layout})
    frames = [source.data.qpos.copy()]
    for _ in range(4):
        source.step(np.r_[0.02, 0.01, -0.01, 0, 0, 0, 1.0])
        frames.append(source.data.qpos.copy())
    source.close()
    env = sim.SteerEnv(task, render=False)
    assert not env.data.xmat.any()
    viewer = MeshcatViewer(env.model, env.data)
    viewer.record(frames, fps=5)
    return viewer, env


@needs_chromium
def test_chromium_draws_the_live_viewer_and_the_saved_page(tmp_path):
    """Screenshots of the canvas: the arm and table in the live viewer (its URL on the local
    meshcat server) and in the saved static HTML; the same live page with every body hidden
    is blank, so the check can fail."""
    viewer, env = replay_of_a_never_reset_env()
    try:
        page_file = viewer.save_html(tmp_path / "replay.html")
        with chromium() as browser:
            page = browser.new_page(viewport={"width": 640, "height": 480})
            live = meshcat_canvas(page, viewer.url)
            wait_for_scene(page, live, "live viewer", save=tmp_path / "live.png")
            viewer.vis["bodies"].set_property("visible", False)
            deadline, blank = time.monotonic() + 60, 1.0
            while blank >= 0.001 and time.monotonic() < deadline:  # the next frames come empty
                time.sleep(0.5)
                blank_png = page.screenshot(clip=live.bounding_box(), timeout=30_000)
                blank = scene_share(blank_png)
            (tmp_path / "blank.png").write_bytes(blank_png)
            assert blank < 0.001, f"{blank} of an empty view's pixels count as scene"
            viewer.vis["bodies"].set_property("visible", True)
            wait_for_scene(page, live, "live viewer, bodies shown again")
            static = meshcat_canvas(page, page_file.as_uri())
            wait_for_scene(page, static, "saved static HTML", save=tmp_path / "static.png")
    finally:
        viewer.close()
        env.close()
