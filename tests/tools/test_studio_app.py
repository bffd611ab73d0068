"""The studio's viser layer without a browser: it serves on localhost only by default, the
GUI's callbacks (obstacles added, resized and removed, bad input) reach the computation and
the page's text, and ``mtm studio`` fails cleanly on a bad config."""

import numpy as np
import pytest

pytest.importorskip("viser", reason="the studio extra (viser) is not installed")

from mtm_jax.tools import cli  # noqa: E402
from mtm_jax.tools.studio.app import Studio  # noqa: E402


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    st = Studio(port=0, snapshot_dir=tmp_path_factory.mktemp("snap"))
    yield st
    st.close()


def test_serves_on_localhost_only_by_default(studio):
    import inspect

    assert studio.server.get_host() == "127.0.0.1"
    assert inspect.signature(Studio).parameters["host"].default == "127.0.0.1"
    args = cli.build_parser().parse_args(["studio"])
    assert (args.host, args.port, args.robot, args.config) == ("127.0.0.1", 8080, "katana",
                                                               None)


def test_obstacle_buttons_and_radius_slider_change_the_scene(studio):
    studio.update(obstacles=(), bounds="none", start=None, goal=None)
    free = studio.scene.morph.copy()
    studio._add_obstacle()  # "Add obstacle": on the morph's middle sample
    (obstacle,) = studio.setup.obstacles
    np.testing.assert_array_equal(obstacle.center, free[len(free) // 2])
    assert studio.gui_obstacle.value == "0"
    studio._resize_obstacle(4.0)  # the radius slider
    assert studio.setup.obstacles[0].radius == 4.0
    sc = studio.scene
    assert sc.certified
    assert np.linalg.norm(sc.morph - np.array(obstacle.center), axis=1).min() >= 4.0 * (1 - 1e-9)
    assert "certified" in studio.gui_status.content and "ms" in studio.gui_status.content
    studio._remove_obstacle()
    assert studio.setup.obstacles == ()
    np.testing.assert_allclose(studio.scene.morph, free, atol=1e-12)


def test_bad_input_is_a_message_in_the_page(studio):
    d = studio.scene.demo
    studio.update(obstacles=(), bounds="box", box_lower=(0.0, 0.0), box_upper=(-1.0, 1.0))
    assert studio.gui_status.content.startswith("**Input refused:**")
    assert "empty" in studio.gui_status.content and studio.scene.morph is None
    studio._request(0.0, bounds="band", box_lower=(-1e3, -1e3), box_upper=(1e3, 1e3))
    assert studio.scene.certified and "certified" in studio.gui_status.content
    # A start dragged into an obstacle.
    studio._add_obstacle()
    studio._request(0.0, source="start", start=tuple(studio.setup.obstacles[0].center))
    assert "inside obstacle 0" in studio.gui_status.content
    studio.update(obstacles=(), start=tuple(d[0]))
    assert studio.scene.certified


def test_an_uploaded_demo_file_is_morphed(studio, tmp_path):
    from types import SimpleNamespace

    from viser import UploadedFile

    from mtm_jax.data import load_lasa

    d = load_lasa("Angle", resample=300).positions[0]
    path = tmp_path / "angle.npy"
    np.save(path, d)
    event = SimpleNamespace(target=SimpleNamespace(value=UploadedFile("angle.npy",
                                                                      path.read_bytes())))
    studio._on_upload(event)
    assert studio.setup.demo_file.endswith("angle.npy") and studio.scene.certified
    np.testing.assert_allclose(studio.scene.demo[[0, -1]], d[[0, -1]], atol=1e-9)
    studio._on_upload(SimpleNamespace(target=SimpleNamespace(value=UploadedFile("x.txt", b"1"))))
    assert "expected a .npy, .npz or .csv" in studio.gui_status.content
    studio.update(demo_file=None, start=None, goal=None)


def test_snapshot_button_writes_configs_and_png(studio):
    paths = studio.snapshot("snap1")
    assert {"sweep", "execute", "png"} <= set(paths)
    assert all(p.exists() for p in paths.values())
    assert "snap1_sweep.yaml" in studio.gui_snapshot_md.content


def test_mtm_studio_with_a_bad_config_is_one_line_on_stderr(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nfoo: 1\n")
    assert cli.main(["studio", "--config", str(bad), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mtm studio: error:") and "expected a sweep config" in err
    assert "Traceback" not in err


def test_mtm_studio_without_viser_says_which_extra(monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "viser", None)  # as if not installed
    assert cli.main(["studio", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "viser" in err and ".[studio]" in err and "Traceback" not in err
