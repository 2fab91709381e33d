"""``snakenav video``: an MP4 that ffprobe reads with the expected duration and frame count, in
the viewer's colours; bad options are refused."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from snakenav import cli

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is not installed (pip install -e '.[viz]')")

TINY = ["--n-elem", "16", "--dt", "2.5e-4", "--no-progress"]


@pytest.fixture(scope="module")
def court_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "court"
    assert cli.main(["simulate", "--court", "court-I", "--lift", "1", "--phase", "0.2", "0.7", "--time", "2",
                     "--record-bodies", "10", *TINY, "--out", str(out)]) == 0
    return out


def _probe(path) -> tuple[float, int]:
    """(duration [s], frames) as ffprobe reads them (imageio-ffmpeg's ffmpeg without ffprobe)."""
    if shutil.which("ffprobe"):
        res = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-show_entries",
                              "format=duration:stream=nb_read_frames,codec_name,width,height", "-of", "json",
                              str(path)], capture_output=True, text=True, check=True)
        info = json.loads(res.stdout)
        st = info["streams"][0]
        assert st["codec_name"] == "h264" and (st["width"], st["height"]) == (480, 352)
        return float(info["format"]["duration"]), int(st["nb_read_frames"])
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(path))
    return float(secs), int(frames)


def test_video_duration_and_frames(court_run, tmp_path):
    out = tmp_path / "run.mp4"
    assert cli.main(["video", str(court_run), "--out", str(out), "--fps", "10", "--size", "480", "352"]) == 0
    duration, frames = _probe(out)
    assert frames == 20  # 2 s of run at 1x, 10 fps
    assert duration == pytest.approx(2.0, abs=0.051)
    # the first frame shows court I in the viewer's colours: the anisotropic disc (grey) in the
    # middle of the isotropic court (the view box lies inside the disc)
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = reader.__next__()
    w, h = meta["size"]
    first = np.frombuffer(reader.__next__(), np.uint8).reshape(h, w, 3).astype(int)
    reader.close()
    colours = first.reshape(-1, 3)
    grey = np.array([0x8C, 0x8C, 0x96])  # plots.MATERIAL_COLOURS["anisotropic"], as in the viewer
    assert (np.abs(colours - grey).max(axis=1) < 12).mean() > 0.05


@pytest.mark.parametrize("view", ["side", "3d"])
def test_other_views(court_run, tmp_path, view):
    out = tmp_path / f"{view}.mp4"
    assert cli.main(["video", str(court_run), "--out", str(out), "--view", view, "--fps", "10", "--speed", "4",
                     "--size", "480", "352"]) == 0
    duration, frames = _probe(out)
    assert frames == 5 and duration == pytest.approx(0.5, abs=0.051)


def test_bad_options_refused(court_run, tmp_path, capsys):
    for args, message in ((["--size", "500", "352"], "multiples of 16"), (["--speed", "0"], "speed must be"),
                          (["--out", str(tmp_path / "x.gif")], "must end in .mp4")):
        with pytest.raises(SystemExit) as exc:
            cli.main(["video", str(court_run), *args])
        assert exc.value.code == 2 and message in capsys.readouterr().err
    (tmp_path / "there.mp4").write_bytes(b"")
    with pytest.raises(SystemExit) as exc:
        cli.main(["video", str(court_run), "--out", str(tmp_path / "there.mp4")])
    assert exc.value.code == 2 and "--overwrite" in capsys.readouterr().err
