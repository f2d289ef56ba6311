"""Tests of wipmpc.viz on a synthetic log (no controller needed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _synthetic_log import make_synthetic_log

from wipmpc.log import SimulationLog
from wipmpc.viz import plots, strobe, video

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
REPO = Path(__file__).resolve().parents[2]


def read_png(path: Path) -> np.ndarray:
    """Checks the PNG signature and returns the pixels (H, W, C)."""
    import imageio.v3 as iio

    assert path.read_bytes()[:8] == PNG_SIGNATURE
    return iio.imread(path)


def assert_valid_png(path: Path, figsize: tuple[float, float], dpi: float) -> None:
    """A PNG of exactly figsize·dpi pixels that is not blank."""
    img = read_png(path)
    assert img.shape[1] == round(figsize[0] * dpi)
    assert img.shape[0] == round(figsize[1] * dpi)
    assert float(img[..., :3].astype(float).var()) > 0.0


def heading(log: SimulationLog, k: int) -> np.ndarray:
    th = log.q[k, 2]
    return np.array([np.cos(th), np.sin(th)])


@pytest.fixture(scope="module")
def nav_log() -> SimulationLog:
    return make_synthetic_log(n_a=4, duration=2.0, dt=0.01)


@pytest.fixture(scope="module")
def hand_log() -> SimulationLog:
    return make_synthetic_log(n_a=4, duration=1.0, task_kind="hand_position", speed=0.1)


# --------------------------------------------------------------------------------------------
# Synthetic log
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_a", [0, 1, 4])
def test_synthetic_log_is_consistent_and_nan_free(n_a: int, tmp_path: Path) -> None:
    log = make_synthetic_log(n_a=n_a, duration=0.5)
    T = len(log.t)
    assert log.q.shape == (T, 4 + n_a) and log.tau.shape == (T, 2 + n_a)
    assert len(log.actuator_names) == 2 + n_a
    assert log.skeleton.shape == (T, len(log.skeleton_names), 3)
    for name in ("axle", "wheel_right", "wheel_left", "body_top"):
        assert name in log.skeleton_names
    for field in ("q", "nu", "tau", "r", "r_d", "skeleton", "eta_u", "eta_u_target"):
        assert np.all(np.isfinite(getattr(log, field))), field
    assert np.all(np.abs(log.tau) <= log.tau_limit + 1e-12)
    # Wheel centres sit at height R, a track apart, on the axle line.
    wr, wl = log.skeleton[:, 1], log.skeleton[:, 2]
    np.testing.assert_allclose(wr[:, 2], log.wheel_radius)
    np.testing.assert_allclose(0.5 * (wr + wl), log.skeleton[:, 0])
    log.save_npz(tmp_path / "log.npz")
    back = SimulationLog.load_npz(tmp_path / "log.npz")
    np.testing.assert_array_equal(back.skeleton, log.skeleton)


# --------------------------------------------------------------------------------------------
# Tracking / torque plots
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_a", [0, 4])
def test_tracking_png_has_requested_size_and_is_not_blank(n_a: int, tmp_path: Path) -> None:
    log = make_synthetic_log(n_a=n_a, duration=1.0)
    path = tmp_path / "sub" / "dir" / "tracking.png"
    out = plots.plot_tracking_and_torques(log, path, "tracking", figsize=(6.0, 5.0), dpi=50)
    assert out == path and path.is_file()
    assert_valid_png(path, (6.0, 5.0), 50)


@pytest.mark.parametrize("n_a", [0, 1, 4])
def test_tracking_figure_content(n_a: int) -> None:
    log = make_synthetic_log(n_a=n_a, duration=1.0)
    fig = plots.build_tracking_and_torques_figure(log, "t", figsize=(6.0, 5.0), dpi=50)
    ax_err, ax_arm, ax_wheel = fig.axes[:3]
    assert len(fig.axes) == 3
    np.testing.assert_allclose(ax_err.lines[0].get_ydata(), log.tracking_error)
    assert ax_wheel.get_xlabel().endswith("[s]")
    for ax in (ax_err, ax_arm, ax_wheel):
        assert "[" in ax.get_ylabel() and "]" in ax.get_ylabel()
    for ax, cols in ((ax_arm, range(2, 2 + n_a)), (ax_wheel, range(2))):
        traces = [ln for ln in ax.lines if ln.get_gid() is None]
        assert [ln.get_label() for ln in traces] == [log.actuator_names[c] for c in cols]
        for ln, c in zip(traces, cols, strict=True):
            np.testing.assert_allclose(ln.get_ydata(), log.tau[:, c])
            limits = [m for m in ax.lines if m.get_gid() == f"limit:{log.actuator_names[c]}"]
            assert sorted(float(m.get_ydata()[0]) for m in limits) == pytest.approx(
                [-log.tau_limit[c], log.tau_limit[c]]
            )
            for m in limits:
                assert m.get_color() == ln.get_color()
                assert m.get_linestyle() != "-"
        legend = ax.get_legend()
        if cols:
            texts = [t.get_text() for t in legend.get_texts()]
            assert all(log.actuator_names[c] in texts for c in cols)
    if n_a == 0:
        assert len(ax_arm.lines) == 0 and ax_arm.get_legend() is None
        assert any("n_a" in t.get_text() for t in ax_arm.texts)


def test_tracking_tolerates_nans_and_infinite_limits(tmp_path: Path) -> None:
    log = make_synthetic_log(n_a=2, duration=1.0)
    log.tau = log.tau.copy()
    log.tau[10:20] = np.nan
    log.r = log.r.copy()
    log.r[30] = np.nan
    log.tau_limit = log.tau_limit.copy()
    log.tau_limit[2] = np.inf
    log.qp_ok = log.qp_ok.copy()
    log.qp_ok[40:45] = False
    fig = plots.build_tracking_and_torques_figure(log, "nan", figsize=(6.0, 5.0), dpi=50)
    ax_arm = fig.axes[1]
    assert not [m for m in ax_arm.lines if m.get_gid() == f"limit:{log.actuator_names[2]}"]
    path = plots.plot_tracking_and_torques(log, tmp_path / "nan.png", "nan", (6.0, 5.0), 50)
    assert_valid_png(path, (6.0, 5.0), 50)


def test_pitch_png_and_content(nav_log: SimulationLog, tmp_path: Path) -> None:
    fig = plots.build_pitch_figure(nav_log, "pitch", figsize=(6.0, 4.0), dpi=50)
    ax_phi, ax_eta = fig.axes
    np.testing.assert_allclose(ax_phi.lines[0].get_ydata(), nav_log.q[:, 3])
    np.testing.assert_allclose(ax_phi.lines[1].get_ydata(), nav_log.phi_star)
    np.testing.assert_allclose(ax_eta.lines[0].get_ydata(), nav_log.eta_u)
    np.testing.assert_allclose(ax_eta.lines[1].get_ydata(), nav_log.eta_u_target)
    assert ax_phi.lines[1].get_linestyle() == "--" and ax_eta.lines[1].get_linestyle() == "--"
    path = plots.plot_pitch(nav_log, tmp_path / "pitch.png", "pitch", (6.0, 4.0), 50)
    assert_valid_png(path, (6.0, 4.0), 50)


# --------------------------------------------------------------------------------------------
# Stroboscopic views
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_frames", [1, 3, 8])
def test_strobe_draws_exactly_n_frames(nav_log: SimulationLog, n_frames: int) -> None:
    sf = strobe.build_stroboscopic_figure(nav_log, "s", n_frames, figsize=(8, 4), dpi=50)
    assert len(sf.robots) == n_frames and len(sf.rows) == n_frames
    for ax in sf.axes.values():
        gids = {a.get_gid() for a in ax.get_children() if (a.get_gid() or "").startswith(strobe.ROBOT_GID_PREFIX)}
        assert len(gids) == n_frames
    assert sf.rows[-1] == len(nav_log.t) - 1
    if n_frames > 1:
        assert sf.rows[0] == 0
        assert np.ptp(np.diff(sf.rows)) <= 1  # regularly spaced
        assert np.all(np.diff(sf.alphas) > 0) and sf.alphas[-1] == pytest.approx(1.0)
    for robot, alpha in zip(sf.robots, sf.alphas, strict=True):
        for arts in robot.values():
            assert all(a.get_alpha() == pytest.approx(alpha) for a in arts.all())


def test_strobe_robot_geometry(nav_log: SimulationLog) -> None:
    sf = strobe.build_stroboscopic_figure(nav_log, "s", 5, figsize=(8, 4), dpi=50)
    R = nav_log.wheel_radius
    names = nav_log.skeleton_names
    i_axle, i_top = names.index("axle"), names.index("body_top")
    for k, robot in zip(sf.rows, sf.robots, strict=True):
        pts = nav_log.skeleton[k]
        h = heading(nav_log, k)
        for rim_line, wi in zip(robot["top"].wheels, nav_log.wheel_point_indices, strict=True):
            xy = np.column_stack(rim_line.get_data())
            # Top view: a segment of length 2R along the heading, centred on the wheel point.
            along = (xy - pts[wi, :2]) @ h
            across = (xy - pts[wi, :2]) @ np.array([-h[1], h[0]])
            assert np.ptp(along) == pytest.approx(2 * R, rel=1e-3)
            np.testing.assert_allclose(across, 0.0, atol=1e-9)
        for rim_line, wi in zip(robot["side"].wheels, nav_log.wheel_point_indices, strict=True):
            xz = np.column_stack(rim_line.get_data())
            # Side view: the projected circle, 2R tall and 2R|cos θ| wide, around the centre.
            assert np.ptp(xz[:, 1]) == pytest.approx(2 * R, rel=1e-3)
            assert np.ptp(xz[:, 0]) == pytest.approx(2 * R * abs(h[0]), rel=1e-3, abs=1e-6)
            np.testing.assert_allclose(xz.mean(axis=0), pts[wi, [0, 2]], atol=0.02 * R)
        body = np.column_stack(robot["side"].body.get_data())
        np.testing.assert_allclose(body, pts[[i_axle, i_top]][:, [0, 2]])
        assert robot["side"].body.get_linewidth() > robot["side"].edges.get_linewidths()[0]
        segs = robot["top"].edges.get_segments()
        assert len(segs) == len(nav_log.skeleton_edges)
        for seg, (a, b) in zip(segs, nav_log.skeleton_edges, strict=True):
            np.testing.assert_allclose(seg, pts[[a, b]][:, :2])


def test_strobe_trajectories_and_equal_aspect(nav_log: SimulationLog, hand_log: SimulationLog) -> None:
    for log, layout in ((nav_log, "row"), (hand_log, "column")):
        sf = strobe.build_stroboscopic_figure(log, "s", 4, figsize=(9, 5), dpi=50, layout=layout)
        r3 = strobe.task_points_3d(log.r)
        for view, ax in sf.axes.items():
            i, j = strobe.VIEW_AXES[view]
            actual = next(ln for ln in ax.lines if ln.get_gid() == "actual")
            desired = next(ln for ln in ax.lines if ln.get_gid() == "desired")
            assert actual.get_color() == strobe.ACTUAL_COLOR
            assert desired.get_color() == strobe.DESIRED_COLOR
            np.testing.assert_allclose(actual.get_xdata(), r3[:, i])
            np.testing.assert_allclose(actual.get_ydata(), r3[:, j])
            # Equal aspect: as many pixels per metre horizontally and vertically.
            px_x = ax.bbox.width / np.ptp(ax.get_xlim())
            px_y = ax.bbox.height / np.ptp(ax.get_ylim())
            assert px_x == pytest.approx(px_y, rel=0.01)
            # Everything drawn is inside the fixed limits.
            pts = log.skeleton.reshape(-1, 3)
            assert ax.get_xlim()[0] <= pts[:, i].min() and pts[:, i].max() <= ax.get_xlim()[1]
            assert ax.get_ylim()[0] <= pts[:, j].min() and pts[:, j].max() <= ax.get_ylim()[1]
        if log.task_kind == "navigation":
            side_actual = next(ln for ln in sf.axes["side"].lines if ln.get_gid() == "actual")
            np.testing.assert_allclose(side_actual.get_ydata(), 0.0)  # ground trajectory
        else:
            assert np.ptp(r3[:, 2]) > 0  # hand task: a genuine 3-D trajectory
        assert sf.axes["side"].get_ylim()[0] <= 0.0  # the ground is in view


@pytest.mark.parametrize("layout", ["row", "column"])
def test_strobe_png(nav_log: SimulationLog, tmp_path: Path, layout: str) -> None:
    path = strobe.plot_stroboscopic(nav_log, tmp_path / "a" / "strobe.png", "strobe", 6, (8.0, 4.0), 50, layout)
    assert_valid_png(path, (8.0, 4.0), 50)


def test_strobe_3d_png(hand_log: SimulationLog, tmp_path: Path) -> None:
    path = strobe.plot_stroboscopic_3d(hand_log, tmp_path / "s3d.png", "3d", 4, (5.0, 4.0), 50)
    assert_valid_png(path, (5.0, 4.0), 50)


def test_strobe_without_arms_or_body_names(tmp_path: Path) -> None:
    log = make_synthetic_log(n_a=0, duration=0.5)
    log.skeleton_names = [f"p{i}" for i in range(len(log.skeleton_names))]
    sf = strobe.build_stroboscopic_figure(log, "", 3, figsize=(6, 3), dpi=40)
    assert all(arts.body is None for robot in sf.robots for arts in robot.values())
    path = strobe.plot_stroboscopic(log, tmp_path / "plain.png", "", 3, (6.0, 3.0), 40)
    assert_valid_png(path, (6.0, 3.0), 40)


def test_frame_indices_rejects_zero() -> None:
    with pytest.raises(ValueError):
        strobe.frame_indices(10, 0)


# --------------------------------------------------------------------------------------------
# Animation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fps", [7, 10, 25, 120])
def test_frame_rows_are_real_time(fps: int) -> None:
    dt, T = 0.01, 123
    t = 0.5 + dt * np.arange(T)
    rows = video.frame_rows(t, fps)
    assert len(rows) == round(T * dt * fps)
    frame_t = t[0] + np.arange(len(rows)) / fps
    assert np.all(np.diff(rows) >= 0)
    assert np.all(t[rows] <= frame_t + 1e-9) and np.all(frame_t < t[rows] + dt + 1e-9)


def _read_frames(path: Path) -> list[np.ndarray]:
    """All frames (H, W, 3) of an MP4 (decoded by ffmpeg) or a GIF."""
    if path.suffix == ".mp4":
        import re

        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
        cmd = [exe, "-v", "info", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"]
        res = subprocess.run(cmd, capture_output=True, check=True)
        w, h = map(int, re.search(rb"Video: .*?, (\d+)x(\d+)", res.stderr).groups())
        raw = np.frombuffer(res.stdout, np.uint8)
        assert raw.size % (w * h * 3) == 0
        return list(raw.reshape(-1, h, w, 3))
    import imageio.v3 as iio

    return list(iio.imread(path, index=None)[..., :3])


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_animation_frame_count_and_even_size(suffix: str, tmp_path: Path) -> None:
    log = make_synthetic_log(n_a=4, duration=1.2, dt=0.02)
    fps = 10
    duration = len(log.t) * (log.t[1] - log.t[0])
    path = tmp_path / "clips" / f"anim{suffix}"
    out = video.write_animation(log, path, fps=fps, title="anim", size=(321, 181), dpi=40)
    assert out == path and path.stat().st_size > 0
    frames = _read_frames(path)
    assert len(frames) == round(duration * fps) == 12
    h, w = frames[0].shape[:2]
    assert (w, h) == (322, 182) and w % 2 == 0 and h % 2 == 0
    assert float(frames[0][..., :3].astype(float).var()) > 0
    # The robot moves: first and last frames differ.
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.1


def test_animation_rejects_unknown_suffix(nav_log: SimulationLog, tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        video.write_animation(nav_log, tmp_path / "x.avi")


def test_animation_frame_shows_requested_row(nav_log: SimulationLog) -> None:
    anim = video._Animator(nav_log, "", (240, 120), 40, "row")
    try:
        a, b = anim.render(0), anim.render(len(nav_log.t) - 1)
        again = anim.render(0)
    finally:
        anim.close()
    assert a.shape == (120, 240, 3) and a.dtype == np.uint8
    assert np.array_equal(a, again)  # blitting restores the background: no trails
    assert not np.array_equal(a, b)


# --------------------------------------------------------------------------------------------
# Import hygiene
# --------------------------------------------------------------------------------------------


def test_importing_viz_does_not_import_matplotlib() -> None:
    code = (
        "import sys; import wipmpc.viz, wipmpc.viz.plots, wipmpc.viz.strobe, wipmpc.viz.video;"
        "bad = [m for m in ('matplotlib', 'imageio') if m in sys.modules];"
        "sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
