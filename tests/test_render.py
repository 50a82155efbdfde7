"""Frame rendering, projection helper and video writing."""

from __future__ import annotations

import gc
import warnings

import imageio.v2 as iio2
import imageio.v3 as iio3
import imageio_ffmpeg
import numpy as np
import pybullet as p
import pytest

from swarm_env.output.render import Camera, render_frame
from swarm_env.output.video import VideoWriter
from swarm_env.robots.world import RobotWorld

GROUND = np.array([217, 217, 217])  # rendered ground colour (0.85 grey)


@pytest.fixture(scope="module")
def world():
    with RobotWorld(6) as w:
        yield w


def swarm_layout(angle0=0.0):
    angles = angle0 + np.linspace(0, 2 * np.pi, 6, endpoint=False)
    return np.stack([5 + 2 * np.cos(angles), 2 * np.sin(angles)], axis=1), angles


def color_mask(image, rgb, tol=40.0):
    return np.linalg.norm(image.astype(float) - np.asarray(rgb, dtype=float), axis=2) < tol


# ---------------------------------------------------------------- camera maths
@pytest.mark.parametrize(
    "camera",
    [
        Camera(),
        Camera(target=(2.0, -1.0), distance=7.0, pitch=-35.0, yaw=20.0, fov=60.0),
        Camera.framing((0.0, 0.0), 9.0, width=320, height=240),
    ],
)
def test_matrices_match_pybullet(camera):
    target = np.array([*camera.target, 0.0])
    up = camera._up()
    view = p.computeViewMatrix(camera.eye.tolist(), target.tolist(), up.tolist())
    proj = p.computeProjectionMatrixFOV(
        camera.fov, camera.width / camera.height, camera.near, camera.far
    )
    # PyBullet returns column-major 4x4 matrices.
    np.testing.assert_allclose(np.reshape(view, (4, 4)).T, camera.view_matrix(), atol=1e-5)
    np.testing.assert_allclose(np.reshape(proj, (4, 4)).T, camera.projection_matrix(), atol=1e-5)


def test_project_top_down_analytic():
    cam = Camera(target=(1.0, 2.0), distance=10.0, fov=90.0, width=400, height=200)
    pixels, visible = cam.project([[1.0, 2.0], [1.0 + 10.0, 2.0], [1.0, 2.0 + 10.0]])
    assert visible.all()
    # tan(45 deg) * 10 m = 10 m from the centre to the top edge (100 px): 10 px per metre.
    np.testing.assert_allclose(pixels[0], [200.0, 100.0])
    np.testing.assert_allclose(pixels[1], [200.0 + 100.0, 100.0])  # +x is to the right
    np.testing.assert_allclose(pixels[2], [200.0, 0.0], atol=1e-9)  # +y is up (row 0)
    _, behind = cam.project([[1.0, 2.0, 20.0]])  # above the eye
    assert not behind[0]
    with pytest.raises(ValueError, match="points"):
        cam.project(np.zeros(3))


def test_framing_fits_the_circle():
    cam = Camera.framing((0.0, 0.0), 9.0, margin=0.5)
    angles = np.linspace(0, 2 * np.pi, 64)
    ring = 9.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    pixels, visible = cam.project(ring)
    assert visible.all()
    assert pixels[:, 1].min() > 0 and pixels[:, 1].max() < cam.height
    assert pixels[:, 0].min() > 0 and pixels[:, 0].max() < cam.width
    # Tight: the 9.5 m disc touches the short (vertical) side.
    edge, _ = cam.project([[0.0, 9.5]])
    assert edge[0, 1] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="radius"):
        Camera.framing((0, 0), 0.0)


def test_camera_validates_fields():
    with pytest.raises(ValueError, match="width"):
        Camera(width=0)
    with pytest.raises(ValueError, match="fov"):
        Camera(fov=180.0)
    with pytest.raises(ValueError, match="far"):
        Camera(near=1.0, far=0.5)
    with pytest.raises(ValueError, match="target"):
        Camera(target=(1.0, 2.0, 3.0))


@pytest.mark.parametrize(
    "camera",
    [
        Camera(target=(0.0, 0.0), distance=12.0),
        Camera(target=(1.0, 0.5), distance=9.0, pitch=-55.0, yaw=30.0),
    ],
)
def test_projection_matches_a_rendered_marker_body(camera):
    # A magenta ball in an otherwise empty world: its pixels' centroid is where the
    # projection helper puts its centre.
    with RobotWorld(1) as w:
        w.reset([[-30.0, -30.0]], [0.0])  # robot out of view
        cid = w.client_id
        centre = (2.0, -1.5, 0.2)
        shape = p.createVisualShape(
            p.GEOM_SPHERE, radius=0.2, rgbaColor=(1, 0, 1, 1), physicsClientId=cid
        )
        p.createMultiBody(0, -1, shape, basePosition=centre, physicsClientId=cid)
        image = render_frame(w, camera)
    mask = color_mask(image, (255, 0, 255), tol=120.0) & (image[:, :, 1] < 80)
    assert mask.sum() > 20
    rows, cols = np.nonzero(mask)
    found = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
    expected, visible = camera.project([centre])
    assert visible[0]
    np.testing.assert_allclose(found, expected[0], atol=1.0)


# ---------------------------------------------------------------- frames
def test_render_frame_shape_and_robots_visible(world):
    positions, headings = swarm_layout()
    world.reset(positions, headings)
    camera = Camera.framing((0.0, 0.0), 9.0)
    image = render_frame(world, camera)
    assert image.shape == (360, 480, 3) and image.dtype == np.uint8
    assert (np.linalg.norm(image.astype(float) - GROUND, axis=2) > 30).sum() > 100
    pixels, _ = camera.project(positions)
    palette = np.array(world.robot_colors, dtype=float)
    for i, (col, row) in enumerate(pixels.astype(int)):
        patch = image[row - 6 : row + 7, col - 6 : col + 7].reshape(-1, 3).astype(float)
        nearest = np.argmin(np.linalg.norm(patch[:, None, :] - palette[None], axis=2), axis=1)
        close = np.linalg.norm(patch - palette[i], axis=1) < 40
        # Each robot shows its own colour where it stands, and not another robot's.
        assert (close & (nearest == i)).sum() >= 10, f"robot {i} not visible"
        assert color_mask(image, world.robot_colors[i]).sum() >= 10


def test_different_states_give_different_frames(world):
    camera = Camera.framing((0.0, 0.0), 9.0)
    world.reset(*swarm_layout(0.0))
    first = render_frame(world, camera)
    world.reset(*swarm_layout(0.5))
    second = render_frame(world, camera)
    assert (np.abs(first.astype(int) - second.astype(int)).sum(axis=2) > 30).sum() > 50
    assert np.array_equal(second, render_frame(world, camera))  # same state, same frame


def test_paths_markers_and_overlay_are_drawn(world):
    world.reset(*swarm_layout())
    camera = Camera.framing((0.0, 0.0), 9.0)
    plain = render_frame(world, camera)
    t = np.linspace(0, 2 * np.pi, 200)
    circle = 5.0 * np.stack([np.cos(t), np.sin(t)], axis=1)
    image = render_frame(
        world,
        camera,
        overlay={"t": 1.25, "T": 10.0, "J": 3.5e4, "max|u|": 0.8, "mode": "DFL"},
        paths=[(circle, (0, 0, 0)), (circle[:50] * 0.5, "#ff0000", 3)],
        markers=[((-5.0, 0.0), (0, 200, 0))],
    )
    assert image.shape == plain.shape and image.dtype == np.uint8
    # Path: a point of the circle (away from robots) is black.
    col, row = camera.project([[0.0, -5.0]])[0][0]
    assert image[int(row), int(col)].max() < 60
    # Marker: its centre pixel has the marker colour.
    mc, mr = camera.project([[-5.0, 0.0]])[0][0].astype(int)
    np.testing.assert_allclose(image[mr, mc], (0, 200, 0), atol=5)
    # Overlay: top-left corner darkened, text pixels bright; rest of the frame untouched
    # except where paths and markers go.
    corner = image[:20, :20].astype(float)
    assert corner.mean() < plain[:20, :20].mean() - 40
    assert image[:60, :80].max() > 200
    assert np.array_equal(image[-40:, -40:], plain[-40:, -40:])
    with pytest.raises(ValueError, match="colour"):
        render_frame(world, camera, markers=[((0, 0), "not-a-colour")])
    with pytest.raises(ValueError, match="paths"):
        render_frame(world, camera, paths=[(np.zeros((3, 3)), "red")])
    with pytest.raises(ValueError, match="overlay"):
        render_frame(world, camera, overlay={"x": [1, 2]})


# ---------------------------------------------------------------- video
def frames(n, shape=(120, 160, 3)):
    out = []
    for i in range(n):
        frame = np.full(shape, 40, np.uint8)
        frame[20:60, 10 * i : 10 * i + 30] = (250, 200, 10)  # moving block: frames differ
        out.append(frame)
    return out


def read_mp4(path):
    # imageio-ffmpeg's reader leaves its pipe objects to the garbage collector (a
    # ResourceWarning in -X dev / -W error runs); collect them here with that warning off.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        with iio2.get_reader(path, format="FFMPEG") as reader:
            out = [frame for frame in reader]
        del reader
        gc.collect()
    assert imageio_ffmpeg.count_frames_and_secs(path)[0] == len(out)
    return out


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_video_round_trip(tmp_path, suffix):
    path = tmp_path / f"clip{suffix}"
    source = frames(7)
    with VideoWriter(path, fps=12) as writer:
        for frame in source:
            writer.append(frame)
        assert writer.frames_written == 7
    assert writer.closed
    back = read_mp4(path) if suffix == ".mp4" else list(iio3.imread(path, index=None))
    assert len(back) == 7
    assert back[0].shape[:2] == (120, 160)
    # Lossy codecs: compare coarsely.
    assert np.abs(back[3][..., :3].astype(float) - source[3]).mean() < 10


def test_mp4_odd_size_is_padded_not_rescaled(tmp_path):
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, fps=10) as writer:
        for frame in frames(3, shape=(101, 151, 3)):
            writer.append(frame)
    back = read_mp4(path)
    assert len(back) == 3 and back[0].shape == (102, 152, 3)


def test_video_rejects_bad_suffix_and_frames(tmp_path):
    with pytest.raises(ValueError, match=r"\.mp4, \.gif"):
        VideoWriter(tmp_path / "clip.avi", fps=10)
    with pytest.raises(ValueError, match="fps"):
        VideoWriter(tmp_path / "clip.mp4", fps=0)
    with pytest.raises(FileNotFoundError, match="directory"):
        VideoWriter(tmp_path / "missing" / "clip.mp4", fps=10)
    with VideoWriter(tmp_path / "clip.gif", fps=10) as writer:
        with pytest.raises(ValueError, match="uint8"):
            writer.append(np.zeros((10, 10, 3)))
        with pytest.raises(ValueError, match="shape"):
            writer.append(np.zeros((10, 10), np.uint8))
        writer.append(np.zeros((10, 10, 3), np.uint8))
        with pytest.raises(ValueError, match="differs"):
            writer.append(np.zeros((12, 10, 3), np.uint8))
    with pytest.raises(RuntimeError, match="closed"):
        writer.append(np.zeros((10, 10, 3), np.uint8))


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_exception_inside_with_keeps_frames_written(tmp_path, suffix):
    path = tmp_path / f"crash{suffix}"
    with pytest.raises(KeyError):
        with VideoWriter(path, fps=10) as writer:
            for i, frame in enumerate(frames(8)):
                if i == 5:
                    raise KeyError("simulation blew up")
                writer.append(frame)
    back = read_mp4(path) if suffix == ".mp4" else list(iio3.imread(path, index=None))
    assert len(back) == 5


def test_render_to_video(tmp_path, world):
    camera = Camera.framing((0.0, 0.0), 9.0)
    path = tmp_path / "swarm.mp4"
    with VideoWriter(path, fps=10) as writer:
        for k in range(4):
            world.reset(*swarm_layout(0.3 * k))
            writer.append(render_frame(world, camera, overlay={"t": 0.1 * k}))
    back = read_mp4(path)
    assert len(back) == 4 and back[0].shape == (360, 480, 3)


# ---------------------------------------------------------------- presets and overlay
def _robot_pixels(image, colors):
    return sum(int(color_mask(image, c, tol=30).sum()) for c in colors)


def test_follow_preset_shows_the_robots_larger_and_all_in_view(world):
    from swarm_env.output.render import camera_preset

    positions, headings = swarm_layout()
    world.reset(positions, headings)
    center = positions.mean(axis=0)
    spread = float(np.max(np.linalg.norm(positions - center, axis=1))) + 0.8
    follow = camera_preset("follow", center=center, view_radius=9.5, spread=spread)
    overview = camera_preset("overview", center=center, view_radius=9.5)
    near = render_frame(world, follow)
    far = render_frame(world, overview)
    assert _robot_pixels(near, world.robot_colors) > 4 * _robot_pixels(far, world.robot_colors)
    pixels, visible = follow.project(positions)
    assert visible.all()
    assert np.all((pixels >= 0) & (pixels < [follow.width, follow.height]))
    # an oblique view: the wheels (dark, 0.15 grey) show beside the chassis
    assert color_mask(near, (38, 38, 38), tol=40).sum() > 30
    with pytest.raises(ValueError, match="camera must be one of"):
        camera_preset("drone", center=center, view_radius=9.5)


def test_paths_are_drawn_under_the_robots(world):
    positions, headings = swarm_layout()
    world.reset(positions, headings)
    camera = Camera.framing((0.0, 0.0), 9.0)
    plain = render_frame(world, camera)
    through = [(np.array([positions[0] - [1, 0], positions[0] + [1, 0]]), (255, 0, 255), 6)]
    image = render_frame(world, camera, paths=through)
    col, row = camera.project(positions[:1])[0][0].astype(int)
    # the robot's own pixels are unchanged, the ground beside it is painted
    assert np.array_equal(image[row, col], plain[row, col])
    left = camera.project(positions[:1] - [0.8, 0])[0][0].astype(int)
    assert np.abs(image[left[1], left[0]].astype(int) - (255, 0, 255)).max() < 10


@pytest.mark.parametrize(("width", "height"), [(480, 360), (1280, 720)])
def test_overlay_text_is_legible_at_the_video_sizes(world, width, height):
    camera = Camera.framing((0.0, 0.0), 9.0, width=width, height=height)
    world.reset(*swarm_layout())
    plain = render_frame(world, camera)
    image = render_frame(world, camera, overlay={"T": "1.00 (target 1)"}, caption="legend")
    bright = np.argwhere((image.min(axis=2) > 240) & (plain.min(axis=2) < 240))
    top = bright[bright[:, 0] < height // 3]
    glyph_height = top[:, 0].max() - top[:, 0].min() + 1  # "T = 1.00 (target 1)"
    assert glyph_height >= 0.035 * height  # >= 12 px at 360 rows, 25 px at 720
    assert glyph_height <= 0.08 * height
    assert (bright[:, 0] > height * 0.9).any()  # the caption at the bottom


@pytest.mark.parametrize("size", range(8, 41))
def test_every_character_is_drawn_at_the_start_of_a_line(size):
    # Glyphs such as "t" at 12-13 px start one pixel left of the pen position; the
    # overlay clips them to the box instead of dropping them.
    from swarm_env.output.overlay import _glyph, _text_alpha

    for char in "tTfjJ=|()0123456789abcxyzW":
        glyph = _glyph(char, size)[0]
        alpha = _text_alpha([char + " ="], size)
        alone = _text_alpha([" ="], size)
        # the character adds at least 60 % of its own ink to the line's coverage
        assert alpha.sum() - alone.sum() >= 0.6 * glyph.sum(), (char, size)


@pytest.mark.parametrize("members, entries", [(6, 6 + 2), (40, 1 + 2)])
def test_plot_legends_name_each_member_only_while_colours_tell_them_apart(
    members, entries, tmp_path, monkeypatch
):
    """Six robots: one legend entry each; forty: one entry for all of them (a legend of
    forty would cover the plot)."""
    import matplotlib.pyplot as plt

    from swarm_env.output import plots

    rng = np.random.default_rng(0)
    xy = rng.normal(size=(20, members, 2))
    captured = []
    real_save = plots._save

    def keep(fig, path):
        captured.append([t.get_text() for t in fig.axes[0].get_legend().get_texts()])
        return real_save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    plots.plot_paths(xy, xy + 0.1, xy[:, 0], tmp_path / "paths.png")
    series = {"t": np.arange(20) * 0.1, "u": xy, "bound": np.full(20, 25.0)}
    plots.plot_inputs(series, tmp_path / "inputs.png")
    plt.close("all")
    paths_legend, inputs_legend = captured
    assert len(paths_legend) == entries  # robots, desired center, swarm-model member
    assert len(inputs_legend) == entries - 1  # members and the bound
    if members > plots.LEGEND_MEMBERS:
        assert f"robots (all {members})" in paths_legend
