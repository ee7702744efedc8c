"""The viewer without a browser: visual geometry, exact pair clearances and their colours,
meshes of primitives, streamlines, episode files, the scene view in a live viser server and the
`view` command's errors."""

from __future__ import annotations

import socket
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from _runtime_helpers import synthetic_model_file
from multiarm_sca.cli import main
from multiarm_sca.scene import load_scene
from multiarm_sca.scene.urdf import merge_urdfs
from multiarm_sca.scene.visual import visual_geometry_model
from multiarm_sca.sim.ground_truth import GroundTruth
from multiarm_sca.viz.clearance import FAR, ClearanceMeter, clearance_colors
from multiarm_sca.viz.errors import ViewerError
from multiarm_sca.viz.meshes import geometry_mesh
from multiarm_sca.viz.replay import load_episode
from multiarm_sca.viz.streamlines import build_obstacles, compute_streamlines, parse_point


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_merged_urdf_keeps_visuals_but_returns_only_collision_meshes(panda_pair):
    xml, meshes, _ = merge_urdfs(panda_pair.spec)
    root = ET.fromstring(xml)
    visual = [m.get("filename", "") for v in root.iter("visual") for m in v.iter("mesh")]
    assert len(visual) == 22 and all(f.endswith(".dae") for f in visual)
    returned = [str(p) for ps in meshes.values() for p in ps]
    assert returned and all("/collision/" in p for p in returned)


def test_visual_model_follows_the_scene_joints(panda_pair, rng):
    gv = visual_geometry_model(panda_pair)
    model = panda_pair.model
    assert len(gv.geometryObjects) == 22
    names = {g.name.rsplit("_", 1)[0] for g in gv.geometryObjects}
    assert "left/panda_link7" in names and "right/panda_hand" in names
    # each visual mesh moves with the link of the same name in the collision model
    coll = {
        model.frames[g.parentFrame].name: g
        for g in panda_pair.geom_model.geometryObjects
        if g.name.endswith("_0") and type(g.geometry).__name__.startswith("BVH")
    }
    q = rng.uniform(panda_pair.lower, panda_pair.upper)
    data = model.createData()
    vd, cd = gv.createData(), panda_pair.geom_model.createData()
    qp = panda_pair.to_pinocchio(q)
    pin.framesForwardKinematics(model, data, qp)
    pin.updateGeometryPlacements(model, data, gv, vd)
    pin.updateGeometryPlacements(model, data, panda_pair.geom_model, cd)
    checked = 0
    for k, g in enumerate(gv.geometryObjects):
        link = model.frames[g.parentFrame].name
        if link in coll:
            j = panda_pair.geom_model.getGeometryId(coll[link].name)
            assert g.parentJoint == coll[link].parentJoint
            # the Panda URDF places both at the link origin
            assert np.allclose(vd.oMg[k].homogeneous, cd.oMg[j].homogeneous)
            checked += 1
    assert checked >= 16


def test_missing_visual_mesh_is_dropped_not_fatal(tmp_path):
    from importlib import resources

    ref = load_scene("panda-pair")
    src = ref.spec.robots[0].urdf
    text = src.read_text().replace("meshes/visual/link3.dae", "meshes/visual/absent.dae")
    (tmp_path / "panda.urdf").write_text(
        text.replace("package://example-robot-data/robots/panda_description", str(src.parents[1]))
    )
    toml = (resources.files("multiarm_sca.scene") / "scenes" / "panda-pair.toml").read_text()
    toml = toml.replace("erd:panda_description/urdf/panda.urdf", "panda.urdf")
    (tmp_path / "scene.toml").write_text(toml.replace('"panda-pair"', '"one-missing"'))
    scene = load_scene(tmp_path / "scene.toml")
    assert len(visual_geometry_model(scene).geometryObjects) == 20  # link3 of both arms dropped
    assert len(scene.collision_pairs) == len(ref.collision_pairs)


def test_pair_clearances_are_exact_and_coloured(panda_pair, rng):
    meter, truth = ClearanceMeter(panda_pair), GroundTruth(panda_pair)
    for q in rng.uniform(panda_pair.lower, panda_pair.upper, size=(3, panda_pair.n_active)):
        c = meter(q)
        exact = truth.clearance(q)
        assert c.per_arm_pair.keys() == exact.keys()
        for key, d in exact.items():
            assert c.per_arm_pair[key] == pytest.approx(d, abs=1e-9)
        k = c.closest(1)[0]
        assert c.distance[k] == pytest.approx(min(exact.values()), abs=1e-9)
        gap = np.linalg.norm(c.points[k, 0] - c.points[k, 1])
        if c.distance[k] > 0:
            assert gap == pytest.approx(c.distance[k], abs=1e-6)
        finite = np.isfinite(c.per_geometry)
        assert finite.sum() == len(panda_pair.geom_model.geometryObjects)
    col = clearance_colors(np.array([-0.01, 0.0, FAR / 2, FAR, 10.0, np.inf]))
    assert col.shape == (6, 3) and col.dtype == np.uint8
    assert (col[0] == col[1]).all() and col[0, 0] > 200 and col[0, 1] < 60  # red at contact
    assert col[3, 1] > col[3, 0] and (col[3] == col[4]).all()  # green from FAR on
    assert col[2, 0] > 200 and col[2, 1] > 180  # yellow half way
    assert (col[5] == 170).all()  # not checked: grey


def test_meshes_of_primitives_fit_their_size():
    import coal

    for geo, half in (
        (coal.Box(0.2, 0.4, 0.6), np.array([0.1, 0.2, 0.3])),
        (coal.Sphere(0.1), np.full(3, 0.1)),
        (coal.Cylinder(0.05, 0.3), np.array([0.05, 0.05, 0.15])),
        (coal.Capsule(0.05, 0.3), np.array([0.05, 0.05, 0.2])),
    ):
        mesh = geometry_mesh(geo)
        assert mesh is not None
        V, F = mesh
        assert F.max() < len(V)
        assert np.allclose(np.abs(V).max(axis=0), half, atol=2e-3)


def test_streamlines_go_around_the_obstacles_to_the_attractor():
    from multiarm_sca.runtime.modulation import LinearDS, ModulatedDS

    obstacles = build_obstacles(
        [
            '{"type": "sphere", "center": [0.5, 0.0, 0.5], "radius": 0.1}',
            '{"type": "box", "center": [0.5, 0.3, 0.4], "half_sizes": [0.05, 0.05, 0.1]}',
        ]
    )
    attractor = np.array([0.9, 0.1, 0.5])
    ds = ModulatedDS(LinearDS(attractor=attractor), obstacles)
    box = np.array([[0.1, -0.3, 0.2], [0.5, 0.5, 0.8]])
    sl = compute_streamlines(ds, box, n_seeds=40, n_steps=120)
    pts = sl.points.reshape(-1, 3)
    assert ds.gammas(pts).min() >= 1.0
    ends = compute_streamlines(ds, box, n_seeds=40, n_steps=400).points[:, 1]
    assert np.linalg.norm(ends - attractor, axis=1).min() < 0.01
    with pytest.raises(ViewerError, match="JSON"):
        build_obstacles(["{not json"])
    with pytest.raises(ViewerError, match="3-D"):
        build_obstacles(['{"type": "sphere", "center": [0, 0], "radius": 1}'])
    with pytest.raises(ViewerError, match="--attractor"):
        parse_point("1,2", "--attractor")


@pytest.fixture(scope="module")
def episode_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("episodes")
    argv = ["-q", "simulate", "--no-sca", "--scenario", "swap,obstacle", "--episodes", "1"]
    assert main([*argv, "--duration", "0.6", "--jobs", "1", "--export", str(out)]) == 0
    return out


def test_exported_episode_loads_and_bad_files_are_refused(episode_dir, tmp_path, capsys):
    scene = load_scene("panda-pair")
    ep = load_episode(episode_dir / "swap-0-nosca.npz", scene)
    assert (ep.scenario, ep.seed, ep.sca) == ("swap", 0, False)
    assert ep.q.shape == (ep.n_steps + 1, 14) and ep.n_steps == 300
    assert ep.time_of(0) == 0.0 and ep.time_of(ep.n_steps) == pytest.approx(0.6)
    starts = ep.contact_starts()
    assert all(ep.collided[k - 1] and (k == 1 or not ep.collided[k - 2]) for k in starts)
    with pytest.raises(ViewerError, match="not found"):
        load_episode(tmp_path / "absent.npz", scene)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ViewerError, match="not an exported episode"):
        load_episode(tmp_path / "other.npz", scene)
    with pytest.raises(ViewerError, match=r"recorded on scene .panda-pair.*not on .panda-trio"):
        load_episode(episode_dir / "swap-0-nosca.npz", load_scene("panda-trio"))
    capsys.readouterr()


def test_view_without_viser_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "viser", None)
    assert main(["view", "panda-pair"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: the viewer needs viser, from the [viewer] extra")
    assert err.count("\n") == 1


def test_view_rejects_bad_options(capsys):
    pytest.importorskip("viser")
    assert main(["view", "panda-pair", "--size", "big"]) == 2  # usage errors
    assert "--size must be WIDTHxHEIGHT" in capsys.readouterr().err
    assert main(["view", "panda-pair", "--q", "1,2,x"]) == 2
    assert "--q: must be comma-separated numbers" in capsys.readouterr().err
    assert main(["view", "no-such-scene"]) == 1  # the work failed
    assert "unknown scene" in capsys.readouterr().err


def test_scene_view_shows_gamma_label_and_clearance(panda_pair, tmp_path, rng):
    pytest.importorskip("viser")
    from multiarm_sca.runtime import save_model
    from multiarm_sca.viz.app import ViewerOptions, serve

    model = save_model(tmp_path / "m.npz", synthetic_model_file(panda_pair, rng))
    viewer = serve(panda_pair, ViewerOptions(models=[str(model)]), port=free_port())
    try:
        view = viewer.view
        q = rng.uniform(panda_pair.lower, panda_pair.upper)
        st = view.set_q(q, sliders=True)
        from multiarm_sca.runtime import load_model

        assert st.gammas[0][1] == pytest.approx(load_model(model, panda_pair).gamma(q))
        assert st.collided == GroundTruth(panda_pair).collided(q)
        text = view.status.content
        assert ("collided (−1)" if st.collided else "free (+1)") in text
        assert f"{st.gammas[0][1]:.4f}" in text and "clearance left–right" in text
        assert [s.value for s in view.sliders] == pytest.approx(q)
        # the sliders drive the view
        view.sliders[0].value = float(panda_pair.lower[0])
        view._from_sliders()
        assert view.state.q[0] == pytest.approx(panda_pair.lower[0])
        assert viewer.url.startswith("http://localhost:")
    finally:
        viewer.stop()


def test_replay_scrubs_the_episode(episode_dir):
    pytest.importorskip("viser")
    from multiarm_sca.viz.app import ViewerOptions, serve

    scene = load_scene("panda-pair")
    path = episode_dir / "obstacle-0-nosca.npz"
    viewer = serve(scene, ViewerOptions(episode=str(path), frame=-1), port=free_port())
    try:
        replay, ep = viewer.replay, load_episode(path, scene)
        assert replay.frame == ep.n_steps
        assert np.allclose(viewer.view.state.q, ep.q[-1])
        replay.show(100)
        assert np.allclose(viewer.view.state.q, ep.q[100])
        assert np.allclose(replay._targets[0].position, ep.targets[100, 0])
        assert "step 100 / 300" in viewer.view.status.content
        replay.toggle()
        assert replay.playing
        replay.toggle()
        assert not replay.playing and viewer.view.state.clearances is not None
    finally:
        viewer.stop()


def test_view_screenshot_option_serves_then_stops(monkeypatch, tmp_path, capsys):
    pytest.importorskip("viser")
    import multiarm_sca.viz.browser as browser

    seen = {}

    def fake(url, path, size, ready):
        seen.update(url=url, size=size)
        path = tmp_path / "shot.png"
        path.write_bytes(b"png")
        return path

    monkeypatch.setattr(browser, "screenshot", fake)
    monkeypatch.setattr(browser, "require_browser", lambda: "chromium")  # any machine
    port = free_port()
    argv = ["view", "--port", str(port), "--screenshot", "x.png", "--size", "640x480"]
    assert main(argv) == 0
    cap = capsys.readouterr()
    out = cap.out
    assert seen == {"url": f"http://localhost:{port}", "size": (640, 480)}
    assert f"viewer at http://localhost:{port}" in out and "screenshot" in out
    with socket.socket() as s:  # the server stopped: the port is free again
        s.bind(("127.0.0.1", port))
    # a bar on stderr named what was built: the view's 4 parts and the first frame
    assert "viewer:" in cap.err and "5/5" in cap.err and "visual meshes" in cap.err
    assert "first configuration" in cap.err and "\r" not in out


def test_view_screenshot_without_chromium_fails_before_serving(monkeypatch, tmp_path, capsys):
    pytest.importorskip("viser")
    import multiarm_sca.viz.app as app
    import multiarm_sca.viz.browser as browser

    def serve(*a, **k):
        raise AssertionError("the server started")

    monkeypatch.setattr(app, "serve", serve)
    monkeypatch.setattr(browser, "find_chromium", lambda: None)
    monkeypatch.delenv("MULTIARM_SCA_CHROMIUM", raising=False)
    argv = ["view", "--port", str(free_port()), "--screenshot", str(tmp_path / "x.png")]
    assert main(argv) == 1  # as the CLI's other failures
    cap = capsys.readouterr()
    assert cap.err.startswith("error: screenshots need Chromium, and none was found")
    assert "make browser" in cap.err and "apt-get install chromium" in cap.err
    assert cap.err.count("\n") == 1 and "viewer at" not in cap.out
    assert not (tmp_path / "x.png").exists()
    monkeypatch.setenv("MULTIARM_SCA_CHROMIUM", str(tmp_path / "none"))
    assert main(argv) == 1
    assert f"MULTIARM_SCA_CHROMIUM={tmp_path / 'none'} is not a file" in capsys.readouterr().err


def test_viewer_opens_at_home_with_one_tab_of_short_sliders_per_arm():
    pytest.importorskip("viser")
    from multiarm_sca.viz.app import ViewerOptions, serve
    from multiarm_sca.viz.scene_view import mark_label, slider_label, start_configuration

    scene = load_scene("examples/scenes/ur5-pair.toml")
    assert np.array_equal(start_configuration(scene), scene.home)
    viewer = serve(scene, ViewerOptions(), port=free_port())
    try:
        view = viewer.view
        assert np.allclose(view.state.q, scene.home)
        assert [s.value for s in view.sliders] == pytest.approx(scene.home)
        assert [s.label for s in view.sliders] == [n.split("/")[-1] for n in scene.joint_names]
        assert all("/" not in s.label for s in view.sliders)
        view.set_q(scene.lower, sliders=True)
        view.sliders[0].value = float(scene.upper[0])  # the sliders still drive the view
        view._from_sliders()
        assert view.state.q[0] == pytest.approx(scene.upper[0])
    finally:
        viewer.stop()
    assert slider_label("left/panda_joint1") == "panda_joint1"
    assert [mark_label(v) for v in (-2.8973, -0.0175, 3.7525, 0.0)] == ["-2.9", "0.0", "3.8", "0.0"]
