"""`g2p animate` and the report's animation, on the simulated sessions of tests/fixtures/
(recorded by the simulated rig: a treadmill session with 2 s attempts and a 4 s babble):
the video decodes with the frames and size it should have, its frames change as the leg
moves, the MuJoCo rendering works off screen, and each bad input is one line with nothing
written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from host_learner.animation.drawing import HEIGHT_PX, LEG_HEIGHT_PX, WIDTH_PX
from host_learner.animation.leg import HIP_HEIGHT_M, SHANK_M, THIGH_M, joint_points
from host_learner.report import write_report
from tests.cli_runs import run_cli

FIXTURES = Path(__file__).parent / "fixtures" / "sessions-v1"
ATTEMPT_ROWS = 160  # 2 s at 78 Hz: one tick in three drawn is 54 frames


@pytest.fixture
def treadmill(tmp_path: Path) -> Path:
    return Path(shutil.copytree(FIXTURES / "treadmill", tmp_path / "treadmill"))


def decode(path: Path) -> tuple[tuple[int, int], list[np.ndarray]]:
    """(width, height) and every frame, (H, W, 3) uint8, of an mp4 or gif."""
    if path.suffix == ".gif":
        from PIL import Image, ImageSequence

        with Image.open(path) as image:
            return image.size, [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(image)]
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    width, height = reader.__next__()["size"]
    return (width, height), [np.frombuffer(raw, np.uint8).reshape(height, width, 3) for raw in reader]


def leg_change(frames: list[np.ndarray]) -> float:
    """Mean absolute change of the leg's part of the picture from the first frame to the middle one."""
    first, middle = (f[:LEG_HEIGHT_PX].astype(float) for f in (frames[0], frames[len(frames) // 2]))
    return float(np.abs(first - middle).mean())


def animate(*args: str | Path) -> tuple[int, str, str]:
    done = run_cli("g2p", ["animate", *args])
    return done.returncode, done.stdout, done.stderr


def files(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*"))


def test_the_leg_model_lengths_are_the_simulated_rigs() -> None:
    from sim_bridge.model import hip_height_in
    from sim_bridge.params import SimParams

    params = SimParams()
    assert (params.thigh_length_m, params.shank_length_m) == (THIGH_M, SHANK_M)
    assert {scene: hip_height_in(params, scene) for scene in ("treadmill", "air")} == HIP_HEIGHT_M
    knee, ankle = joint_points(np.array([0.0, 90.0]), np.array([0.0, -90.0]))
    np.testing.assert_allclose(knee, [[0.0, -THIGH_M], [THIGH_M, 0.0]], atol=1e-12)
    np.testing.assert_allclose(ankle, [[0.0, -THIGH_M - SHANK_M], [THIGH_M, -SHANK_M]], atol=1e-12)


def test_the_best_attempt_as_mp4_plays_in_real_time_and_moves(treadmill: Path, tmp_path: Path) -> None:
    out = tmp_path / "best.mp4"
    status, stdout, stderr = animate(treadmill, "--out", out, "--json")
    assert status == 0, stderr
    report = json.loads(stdout)
    assert report["run_id"] == "treadmill-a001" and report["label"].startswith("attempt 1 (best)")
    assert (report["step"], report["fps"], report["frames"]) == (3, 26.0, 54)
    size, frames = decode(out)
    assert size == (WIDTH_PX, HEIGHT_PX) and len(frames) == 54 == -(-ATTEMPT_ROWS // 3)
    assert leg_change(frames) > 1.0


def test_the_babble_as_gif_and_its_first_seconds(treadmill: Path, tmp_path: Path) -> None:
    out = tmp_path / "babble.gif"
    status, stdout, stderr = animate(treadmill, "--attempt", "babble", "--seconds", "1.5", "--out", out)
    assert status == 0, stderr
    assert "78 Hz log, 1 tick in 3 drawn: 39 frames at 26 fps, real time" in stdout
    size, frames = decode(out)
    assert size == (WIDTH_PX, HEIGHT_PX) and len(frames) == 39
    assert leg_change(frames) > 1.0


def test_the_default_out_is_the_run_id_here(treadmill: Path, tmp_path: Path) -> None:
    done = run_cli("g2p", ["animate", treadmill, "--attempt", "2"], cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "treadmill-a002.mp4").is_file()


def test_mujoco_renders_the_logged_poses_off_screen(treadmill: Path, tmp_path: Path) -> None:
    out = tmp_path / "mujoco.mp4"
    status, stdout, stderr = animate(treadmill, "--render", "mujoco", "--out", out, "--seconds", "1")
    assert status == 0, stderr
    size, frames = decode(out)
    assert size == (WIDTH_PX, HEIGHT_PX) and len(frames) == 26
    assert leg_change(frames) > 1.0


def test_the_report_shows_the_best_attempt_beside_the_page(treadmill: Path) -> None:
    rendered, page = write_report(treadmill)
    assert [v.name for v in rendered.videos] == ["best_attempt.mp4"]
    assert '<video src="best_attempt.mp4"' in page.read_text()
    size, frames = decode(treadmill / "best_attempt.mp4")
    assert size == (WIDTH_PX, HEIGHT_PX) and len(frames) == 54  # the attempt is shorter than the clip


@pytest.mark.parametrize(("args", "message"), [
    (["--attempt", "9"], "--attempt 9: {s} has attempts 1 to 2"),
    (["--attempt", "0"], "--attempt: 0 is not a run (they count from 1)"),
    (["--attempt", "fast"], "--attempt: 'fast' is not best, babble or a number"),
    (["--out", "{t}/video.avi"], "--out: {t}/video.avi must end in .mp4 or .gif"),
    (["--out", "{t}"], "--out: {t} is a folder; give the file to write"),
    (["--out", "{t}/no/such/folder/a.mp4"], "--out: the folder {t}/no/such/folder does not exist"),
    (["--out", "/proc/a.mp4"], "--out: the folder /proc is not writable"),
])
def test_bad_input_is_one_line_and_nothing_is_written(treadmill: Path, tmp_path: Path, args: list[str],
                                                      message: str) -> None:
    before = files(tmp_path)
    status, stdout, stderr = animate(treadmill, *[a.format(t=tmp_path) for a in args])
    assert status == 1 and stdout == ""
    assert stderr == f"g2p: error: {message.format(s=treadmill, t=tmp_path)}\n"
    assert files(tmp_path) == before


def test_an_existing_out_is_replaced_only_with_force(treadmill: Path, tmp_path: Path) -> None:
    out = tmp_path / "a.mp4"
    out.write_bytes(b"keep")
    status, _, stderr = animate(treadmill, "--out", out)
    assert status == 1 and stderr == f"g2p: error: --out: {out} exists (give --force to replace it)\n"
    assert out.read_bytes() == b"keep"
    status, _, stderr = animate(treadmill, "--out", out, "--force")
    assert status == 0, stderr
    assert len(decode(out)[1]) == 54


def test_a_session_without_runs_is_one_line(tmp_path: Path) -> None:
    # a format-1 air session recorded its results, not its runs as steps
    session = Path(shutil.copytree(FIXTURES / "air-single", tmp_path / "air-single"))
    status, _, stderr = animate(session, "--out", tmp_path / "a.mp4")
    assert status == 1 and stderr == f"g2p: error: {session} has recorded no runs: nothing to animate\n"
    assert not (tmp_path / "a.mp4").exists()


def test_a_hardware_session_is_drawn_but_not_rendered_by_mujoco(treadmill: Path, tmp_path: Path) -> None:
    meta_path = treadmill / "session.json"
    meta = json.loads(meta_path.read_text())
    meta["hello"] = {**meta["hello"], "rig": "hardware"}
    del meta["hello"]["features"]["scene"]
    meta_path.write_text(json.dumps(meta))
    out = tmp_path / "a.mp4"
    status, _, stderr = animate(treadmill, "--render", "mujoco", "--out", out)
    assert status == 1 and stderr == (
        "g2p: error: --render mujoco replays a simulated session into its model; treadmill was "
        "recorded on the 'hardware' rig (draw it without --render mujoco)\n")
    assert not out.exists()
    status, _, stderr = animate(treadmill, "--attempt", "babble", "--seconds", "0.5", "--out", out)
    assert status == 0, stderr


def test_no_gl_backend_is_one_line_and_nothing_is_written(treadmill: Path, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setenv("__EGL_VENDOR_LIBRARY_FILENAMES", str(tmp_path / "no-vendor.json"))
    out = tmp_path / "a.mp4"
    status, _, stderr = animate(treadmill, "--render", "mujoco", "--out", out)
    assert status == 1 and stderr.count("\n") == 1
    assert stderr.startswith("g2p: error: --render mujoco: ") and "MUJOCO_GL=egl" in stderr
    assert "apt-get install libegl1 libegl-mesa0" in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["treadmill"]
