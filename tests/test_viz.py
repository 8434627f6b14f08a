"""The viewer rendered by a real headless Chromium (WebGL in software), its server, its meshes, and the angle plot."""

from __future__ import annotations

import errno
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from ckf_pin.examples import example_path
from ckf_pin.urdf import template_path
from ckf_pin.viz.human import human_visual_model, load_human
from ckf_pin.viz.resources import example_robot_data_dir
from ckf_pin.viz.scene import SkeletonScene
from matplotlib.image import imread
from scipy import ndimage

from ckf_pin.cli import main
from ckf_pin.errors import InputError
from ckf_pin.model import SubjectModel

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"),
                                    reason="chromium not installed (CI installs it; there this test never skips)")


def screenshot(url: str, out: Path, wait_ms: int = 4000, attempts: int = 10) -> np.ndarray:
    """A headless Chromium screenshot of a page (800 x 600), as an RGBA image.

    Headless Chromium hangs for good on a page under virtual time, often on
    this machine (measured: about half of the runs of the 8 MB human-mesh page
    hang; a good run takes 2-5 s): such a run is ended after 15 s (its whole
    process group) and tried again, up to ``attempts`` times.
    """
    assert CHROMIUM is not None, "CI must install Debian's chromium"
    for attempt in range(attempts):
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
               "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--no-first-run", f"--user-data-dir={out.parent / f'chrome-{out.stem}-{attempt}'}",
               "--window-size=800,600", f"--virtual-time-budget={wait_ms}", f"--screenshot={out}", url]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            continue
        assert proc.returncode == 0, f"chromium failed on {url}"
        return imread(out)
    raise AssertionError(f"chromium hung {attempts} times on {url}")


def body_mask(image: np.ndarray) -> np.ndarray:
    """Pixels of the drawn body: its largest blob of non-background colour.

    meshcat's background is a vertical gradient, so each row's median is its
    background colour (the body is narrower than half the view). An opening
    removes the thin floor grid, IMU triads and distance rods; the largest
    connected blob left out of them is the body (not meshcat's controls bar).
    """
    rgb = image[..., :3]
    differs = np.abs(rgb - np.median(rgb, axis=1, keepdims=True)).sum(axis=2) > 0.25
    solid = ndimage.binary_opening(differs, structure=np.ones((7, 7)))
    labels, n = ndimage.label(solid)
    if n == 0:
        return solid
    sizes = ndimage.sum(solid, labels, index=np.arange(1, n + 1))
    return labels == (1 + int(np.argmax(sizes)))


def vertical_extent(mask: np.ndarray) -> tuple[int, int]:
    """First and last image rows holding the mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    assert rows.size, "nothing drawn"
    return int(rows[0]), int(rows[-1])


@pytest.fixture(scope="module")
def estimate(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("viz")
    est = tmp / "est.csv"
    assert main(["run", str(example_path("treadmill_walk")), "-o", str(est), "--no-progress"]) == 0
    return est


@needs_chromium
def test_standalone_page_draws_a_moving_skeleton(estimate, tmp_path):
    page = tmp_path / "page.html"
    assert main(["view", str(estimate), "--reference", str(example_path("treadmill_walk")),
                 "--html", str(page)]) == 0
    text = page.read_text()
    assert "MeshCat.Viewer" in text and "ckfSeekFromHash" in text and "http://" not in text.split("<script>")[0]
    a = body_mask(screenshot(page.as_uri() + "#t=1.0", tmp_path / "a.png"))
    b = body_mask(screenshot(page.as_uri() + "#t=2.6", tmp_path / "b.png"))
    assert a.sum() > 4000 and b.sum() > 4000  # the body is drawn
    assert (a ^ b).sum() > 1500  # and it moved between the two times


def _children(pid: int) -> list[int]:
    """Processes whose parent is pid (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _listening(pid: int | None = None, port: int | None = None) -> list[tuple[str, int]]:
    """(address, port) of TCP sockets in LISTEN state, of one process and/or on one port (from /proc/net)."""
    inodes = None
    if pid is not None:
        inodes = set()
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    out = []
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            local, state, inode = cols[1], cols[3], cols[9]
            if state != "0A" or (inodes is not None and inode not in inodes):
                continue
            hex_ip, hex_port = local.split(":")
            raw = bytes.fromhex(hex_ip)
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # /proc words are little-endian
            address = socket.inet_ntop(family, raw)
            if port is None or int(hex_port, 16) == port:
                out.append((address, int(hex_port, 16)))
    return out


@pytest.fixture(scope="module")
def short_walk(tmp_path_factory):
    """A short subject (1.20 m) walking for 4 s, synthesised through its model: (URDF, reference.csv)."""
    tmp = tmp_path_factory.mktemp("short")
    assert main(["calibrate", "--height", "1.2", "--sex", "female", "-o", str(tmp / "short.urdf")]) == 0
    assert main(["synth", "walk", "--model", str(tmp / "short.urdf"), "--duration", "4",
                 "-o", str(tmp / "walk")]) == 0
    return tmp / "short.urdf", tmp / "walk" / "reference.csv"


@pytest.fixture(scope="module")
def tall_walk(tmp_path_factory):
    """A tall subject (2.00 m) walking for 4 s: (URDF, reference.csv)."""
    tmp = tmp_path_factory.mktemp("tall")
    assert main(["calibrate", "--height", "2.0", "--sex", "male", "-o", str(tmp / "tall.urdf")]) == 0
    assert main(["synth", "walk", "--model", str(tmp / "tall.urdf"), "--duration", "4",
                 "-o", str(tmp / "walk")]) == 0
    return tmp / "tall.urdf", tmp / "walk" / "reference.csv"


class _Viewer:
    """`ckf-pin view` as a live server in a subprocess: its URL and its meshcat server's pid."""

    def __init__(self, args: list[str]) -> None:
        exe = str(Path(sys.executable).with_name("ckf-pin"))
        self.proc = subprocess.Popen([exe, "view", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.url = None
        deadline = time.time() + 90
        while time.time() < deadline and self.url is None:
            line = self.proc.stdout.readline()
            if not line:
                break
            if "meshcat viewer:" in line:
                self.url = line.split("meshcat viewer:")[1].split()[0]
        assert self.url, f"the viewer printed no URL: {self.proc.stderr.read() if self.proc.poll() is not None else ''}"
        self.port = int(self.url.split(":")[2].split("/")[0])
        self.servers = _children(self.proc.pid)
        assert len(self.servers) == 1, f"expected one meshcat server process, found {self.servers}"

    def stop(self) -> str:
        self.proc.send_signal(signal.SIGINT)
        out, _ = self.proc.communicate(timeout=30)
        return out


def _gone(pid: int) -> bool:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return True
    return fields[0] == "Z"


@needs_chromium
def test_live_viewer_serves_the_skeleton_and_stops_cleanly(estimate, tmp_path):
    viewer = _Viewer([str(estimate), "--reference", str(example_path("treadmill_walk"))])
    try:
        # a live server: a page opened before the first scene has arrived shows only meshcat's controls
        # (once in CI, on a loaded machine), so up to three looks, each waiting longer
        for attempt in range(3):
            shot = body_mask(screenshot(viewer.url, tmp_path / f"live{attempt}.png", wait_ms=6000 + 4000 * attempt))
            if shot.sum() > 4000 and np.ptp(np.flatnonzero(shot.any(axis=1))) + 1 >= shot.shape[0] / 3:
                break
        assert shot.sum() > 4000
        top, bottom = vertical_extent(shot)
        assert bottom - top + 1 >= shot.shape[0] / 3  # framed as the page is, also while meshes stream in
    finally:
        out = viewer.stop()
    assert viewer.proc.returncode == 0 and "viewer stopped" in out
    time.sleep(0.5)
    assert all(_gone(pid) for pid in viewer.servers), "an orphan meshcat server is still running"


def test_live_viewer_listens_on_loopback_only_by_default(short_walk):
    urdf, walk = short_walk
    viewer = _Viewer([str(walk), "--model", str(urdf), "--style", "sticks"])
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        with socket.create_connection(("127.0.0.1", viewer.port), timeout=5):
            pass  # the web port accepts a connection on 127.0.0.1
        # the server's listening socket on the web port is bound to 127.0.0.1 alone: not 0.0.0.0, no IPv6 wildcard
        assert _listening(pid=viewer.servers[0], port=viewer.port) == [("127.0.0.1", viewer.port)]
        # and so is every socket it listens on (the ZeroMQ command port too)
        server_sockets = _listening(pid=viewer.servers[0])
        assert len(server_sockets) == 2 and {a for a, _ in server_sockets} == {"127.0.0.1"}
    finally:
        viewer.stop()
    assert viewer.proc.returncode == 0


def test_live_viewer_listens_where_host_says(short_walk):
    urdf, walk = short_walk
    viewer = _Viewer([str(walk), "--model", str(urdf), "--style", "sticks", "--host", "127.0.0.2"])
    try:
        assert viewer.url.startswith("http://127.0.0.2:")
        with socket.create_connection(("127.0.0.2", viewer.port), timeout=5):
            pass
        assert _listening(pid=viewer.servers[0], port=viewer.port) == [("127.0.0.2", viewer.port)]
        others = [a for a, _ in _listening(port=viewer.port) if a in ("127.0.0.1", "0.0.0.0", "::")]
        if not others:  # (another process on this machine may hold 127.0.0.1 on the same port number)
            with pytest.raises(ConnectionRefusedError):
                socket.create_connection(("127.0.0.1", viewer.port), timeout=5).close()
        # ZeroMQ (commands from Python) stays on 127.0.0.1 whatever --host is
        assert ("127.0.0.1", viewer.port) not in _listening(pid=viewer.servers[0])
        assert any(a == "127.0.0.1" for a, _ in _listening(pid=viewer.servers[0]))
    finally:
        viewer.stop()


def test_live_viewer_refuses_a_host_it_cannot_listen_on(short_walk, capsys):
    urdf, walk = short_walk
    # 203.0.113.7 (TEST-NET-3) is no address of this machine: binding fails at once, nothing is sent
    assert main(["view", str(walk), "--model", str(urdf), "--style", "sticks", "--host", "203.0.113.7"]) == 2
    err = capsys.readouterr().err
    assert "--host" in err and "203.0.113.7" in err and os.strerror(errno.EADDRNOTAVAIL) in err


def test_notebook_show_serves_on_loopback(short_walk):
    from ckf_pin.viz import show

    urdf, walk = short_walk
    vis = show(urdf, walk, style="sticks")
    proc = vis.window.server_proc
    try:
        url = vis.url()
        port = int(url.split(":")[2].split("/")[0])
        assert url.startswith("http://127.0.0.1:")
        assert _listening(pid=proc.pid, port=port) == [("127.0.0.1", port)]
    finally:
        proc.kill()
        proc.wait(timeout=10)


@needs_chromium
@pytest.mark.parametrize("subject", ["short", "tall"])
def test_standalone_page_opens_framed_on_the_subject(subject, short_walk, tall_walk, tmp_path):
    urdf, walk = short_walk if subject == "short" else tall_walk
    page = tmp_path / "page.html"
    assert main(["view", str(walk), "--model", str(urdf), "--html", str(page)]) == 0
    masks = []
    for t in ("1.0", "2.0"):
        image = screenshot(page.as_uri() + f"#t={t}", tmp_path / f"{subject}-{t}.png")
        mask = body_mask(image)
        top, bottom = vertical_extent(mask)
        height = image.shape[0]
        assert (bottom - top + 1) >= height / 3, f"the body spans {bottom - top + 1} of {height} rows"
        assert top > 0 and bottom < height - 1, "the body is cut off by the view's edge"
        masks.append(mask)
    assert (masks[0] ^ masks[1]).sum() > 1500  # the body moved between the two times
def test_plot(estimate, tmp_path):
    out = tmp_path / "angles.png"
    assert main(["plot", str(estimate), "--reference", str(example_path("treadmill_walk")), "-o", str(out)]) == 0
    image = imread(out)
    assert image.shape[0] > 500 and image.shape[1] > 800
    assert (image[..., :3].std(axis=2) > 0.1).sum() > 2000  # coloured curves were drawn


def test_view_needs_a_model(estimate, capsys):
    assert main(["view", str(estimate), "--html", "x.html"]) == 2
    assert "--model" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- mesh files

HUMAN_MESHES = example_robot_data_dir() / "robots" / "human_description" / "meshes"


def _urdf_with_mesh(directory: Path, filename: str, link: str = "left_thigh") -> Path:
    """The template subject with one extra mesh visual on a link, written into directory."""
    tree = ET.parse(template_path())
    element = next(e for e in tree.getroot().iter("link") if e.get("name") == link)
    visual = ET.SubElement(element, "visual", name="extra_mesh")
    ET.SubElement(ET.SubElement(visual, "geometry"), "mesh", filename=filename)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "subject.urdf"
    tree.write(path)
    return path


def page_commands(page: Path) -> list[dict]:
    """The meshcat commands a standalone page replays (decoded from its base64 msgpack blobs)."""
    import base64
    import re

    import umsgpack

    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page.read_text())
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _objects(page: Path) -> dict[str, str]:
    """Path -> object type of every set_object in a page ('_meshfile' for a mesh file)."""
    out = {}
    for cmd in page_commands(page):
        if cmd["type"] == "set_object":
            obj = cmd["object"]
            kinds = [geo["type"] for geo in obj.get("geometries", [])] or [obj["object"]["type"]]
            out[cmd["path"].removeprefix("/meshcat")] = kinds[0]
    return out


def _refusal(urdf: Path) -> str:
    model = SubjectModel.from_urdf(urdf)
    for style in ("sticks", "human"):
        with pytest.raises(InputError) as info:
            SkeletonScene(model, urdf, style=style)
    return str(info.value)


def test_mesh_outside_the_urdf_directory_is_refused(tmp_path):
    secret = tmp_path / "elsewhere" / "secret.stl"
    secret.parent.mkdir()
    shutil.copy(HUMAN_MESHES / "foot_mesh.STL", secret)  # a real mesh: refused for where it is, not what
    cases = {
        "file:///etc/passwd": "/etc/passwd",
        str(secret): str(secret),
        "../elsewhere/secret.stl": str(secret),
        "meshes/../../elsewhere/secret.stl": str(secret),
        "file://" + str(secret): str(secret),
    }
    for i, (filename, resolved) in enumerate(cases.items()):
        urdf = _urdf_with_mesh(tmp_path / f"subject{i}", filename)
        message = _refusal(urdf)
        assert str(urdf) in message and "link left_thigh" in message and filename in message, message
        assert resolved in message and "outside" in message, message


def test_symlink_out_of_the_urdf_directory_is_refused(tmp_path):
    urdf = _urdf_with_mesh(tmp_path / "subject", "meshes/bone.stl", link="right_shank")
    (urdf.parent / "meshes").mkdir()
    (urdf.parent / "meshes" / "bone.stl").symlink_to("/etc/passwd")
    message = _refusal(urdf)
    assert "link right_shank" in message and "meshes/bone.stl" in message and "/etc/passwd" in message


def test_collada_texture_outside_is_refused(tmp_path):
    urdf = _urdf_with_mesh(tmp_path / "subject", "meshes/bone.dae")
    (urdf.parent / "meshes").mkdir()
    (urdf.parent / "meshes" / "bone.dae").write_text(
        '<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1"><library_images>'
        '<image id="skin"><init_from>../../../etc/shadow</init_from></image></library_images></COLLADA>')
    message = _refusal(urdf)
    assert "meshes/bone.dae" in message and "../../../etc/shadow" in message and "link left_thigh" in message


def test_unknown_package_and_other_schemes_are_refused(tmp_path):
    for i, filename in enumerate(["package://no-such-package-ckf/meshes/a.stl", "http://127.0.0.1/a.stl",
                                  "package://example-robot-data/../../../../etc/passwd"]):
        urdf = _urdf_with_mesh(tmp_path / f"s{i}", filename)
        message = _refusal(urdf)
        assert str(urdf) in message and "link left_thigh" in message and filename in message


def test_refusal_from_the_command_line(short_walk, tmp_path, capsys):
    _, walk = short_walk
    urdf = _urdf_with_mesh(tmp_path / "subject", "file:///etc/passwd", link="pelvis")
    assert main(["view", str(walk), "--model", str(urdf), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert str(urdf) in err and "link pelvis" in err and "file:///etc/passwd" in err
    assert not (tmp_path / "x.html").exists()


def test_meshes_in_the_urdf_directory_and_installed_packages_are_drawn(short_walk, tmp_path):
    _, walk = short_walk
    urdf = _urdf_with_mesh(tmp_path / "subject", "meshes/bone.stl")
    (urdf.parent / "meshes").mkdir()
    shutil.copy(HUMAN_MESHES / "knee_mesh.STL", urdf.parent / "meshes" / "bone.stl")
    tree = ET.parse(urdf)
    shank = next(e for e in tree.getroot().iter("link") if e.get("name") == "right_shank")
    visual = ET.SubElement(shank, "visual", name="pkg_mesh")
    ET.SubElement(ET.SubElement(visual, "geometry"), "mesh", scale="0.005 0.005 0.005",
                  filename="package://example-robot-data/robots/human_description/meshes/foot_mesh.STL")
    tree.write(urdf)
    scene = SkeletonScene(SubjectModel.from_urdf(urdf), urdf, style="sticks")
    paths = {obj.name: Path(obj.meshPath) for obj in scene.geom_model.geometryObjects
             if obj.meshPath.lower().endswith(".stl")}
    assert paths == {"left_thigh_1": (urdf.parent / "meshes" / "bone.stl").resolve(),
                     "right_shank_2": (HUMAN_MESHES / "foot_mesh.STL").resolve()}
    page = tmp_path / "page.html"
    assert main(["view", str(walk), "--model", str(urdf), "--style", "sticks", "--html", str(page)]) == 0
    objects = _objects(page)
    assert objects["/ckf/estimate/left_thigh_1/shape"] == "_meshfile"  # both meshes went into the page
    assert objects["/ckf/estimate/right_shank_2/shape"] == "_meshfile"


# ---------------------------------------------------------------------------------------------- human style

def test_human_meshes_follow_the_subject_segments(asymmetric_model):
    """Each mesh is scaled by its segment's length (left and right differ) and sits on the subject's joints."""
    human, human_geom = load_human()
    geom = human_visual_model(asymmetric_model)
    names = {obj.name for obj in geom.geometryObjects}
    for side in ("left", "right"):
        assert {f"{side}_thigh_upperleg_mesh", f"{side}_shank_lowerleg_mesh", f"{side}_shank_knee_mesh",
                f"{side}_shank_foot_mesh"} <= names
    assert "pelvis_pelvis_mesh" in names
    human_scale = {Path(o.meshPath).stem.lower(): np.asarray(o.meshScale) for o in human_geom.geometryObjects}
    human_len = {name: np.linalg.norm(human.jointPlacements[human.getJointId(joint)].translation)
                 for name, joint in (("thigh", "left_knee_Z"), ("shank", "left_ankle_Z"))}
    m = asymmetric_model
    data = m.model.createData()
    q0 = pin.neutral(m.model)
    pin.framesForwardKinematics(m.model, data, q0)
    gdata = geom.createData()
    pin.updateGeometryPlacements(m.model, data, geom, gdata)
    for side in ("left", "right"):
        thigh = geom.geometryObjects[geom.getGeometryId(f"{side}_thigh_upperleg_mesh")]
        shank = geom.geometryObjects[geom.getGeometryId(f"{side}_shank_lowerleg_mesh")]
        np.testing.assert_allclose(np.asarray(thigh.meshScale) / human_scale["upperleg_mesh"],
                                   m.thigh_length_m(side) / human_len["thigh"], rtol=1e-9)
        np.testing.assert_allclose(np.asarray(shank.meshScale) / human_scale["lowerleg_mesh"],
                                   m.shank_length_m(side) / human_len["shank"], rtol=1e-9)
        # the knee cap is at the subject's knee and the foot hangs from its ankle
        for mesh, frame in (("knee_mesh", "knee"), ("foot_mesh", "ankle")):
            placed = gdata.oMg[geom.getGeometryId(f"{side}_shank_{mesh}")].translation
            np.testing.assert_allclose(placed, m.frame_placement(q0, f"{side}_{frame}")[1], atol=1e-9)
        # the thigh mesh spans (about) hip to knee
        zs = np.asarray(thigh.geometry.vertices()) @ gdata.oMg[geom.getGeometryId(thigh.name)].rotation.T[:, 2]
        zs = zs + gdata.oMg[geom.getGeometryId(thigh.name)].translation[2]
        hip_z, knee_z = (m.frame_placement(q0, f"{side}_{f}")[1][2] for f in ("hip", "knee"))
        assert abs(zs.max() - zs.min() - (hip_z - knee_z)) < 0.25 * (hip_z - knee_z)
    assert m.thigh_length_m("left") != m.thigh_length_m("right")  # the check above tells the sides apart


def test_style_sticks_keeps_the_primitive_skeleton(short_walk, tmp_path):
    urdf, walk = short_walk
    sticks = SkeletonScene(SubjectModel.from_urdf(urdf), urdf, style="sticks")
    human = SkeletonScene(SubjectModel.from_urdf(urdf), urdf, style="human")
    assert {obj.meshPath for obj in sticks.geom_model.geometryObjects} == {"BOX", "SPHERE", "CYLINDER"}
    assert len(sticks.geom_model.geometryObjects) == len(list(ET.parse(urdf).getroot().iter("visual")))
    assert all(obj.meshPath.endswith(".STL") for obj in human.geom_model.geometryObjects)
    for style, expected in (("sticks", "left_thigh_0"), ("human", "left_thigh_upperleg_mesh")):
        page = tmp_path / f"{style}.html"
        assert main(["view", str(walk), "--model", str(urdf), "--style", style, "--html", str(page)]) == 0
        assert f"/ckf/estimate/{expected}/shape" in _objects(page)
    with pytest.raises(SystemExit):
        main(["view", str(walk), "--model", str(urdf), "--style", "stick", "--html", str(page)])


def test_a_server_on_every_interface_names_this_machine_not_0000():
    """--host 0.0.0.0 listens everywhere; the URL it prints must be one another machine can open."""
    proc = subprocess.Popen([sys.executable, "-P", "-u", "-m", "ckf_pin.viz.server", "--host", "0.0.0.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = [proc.stdout.readline().strip() for _ in range(2)]
    finally:
        proc.kill()
        proc.wait(timeout=30)
    url = next(line.split("=", 1)[1] for line in lines if line.startswith("web_url="))
    assert url.startswith(f"http://{socket.gethostname()}:") and "0.0.0.0" not in url
