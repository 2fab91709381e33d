"""``snakenav video``: an MP4 of a run folder (:mod:`snakenav.viewer.video`)."""

from __future__ import annotations

from ..viewer.video import VideoConfig, run_video

Config = VideoConfig
HELP = "write an MP4 video (top, side or 3D view) of a simulate, reach or sweep run folder"


def run(config: VideoConfig) -> None:
    run_video(config)
