"""Where a trained model came from: the command that made it, the commit of the code and the
videos it learned from."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any


def command_line() -> str:
    """This process's command, as a user would type it (``python -m sim_runner ...``)."""
    if sys.argv and sys.argv[0].endswith(("__main__.py", "sim_runner")):
        return " ".join(["python -m sim_runner", *sys.argv[1:]])
    return " ".join(sys.argv)


def git_commit() -> str | None:
    """The working tree's commit (with -dirty), or None outside a git checkout."""
    try:
        root = Path(__file__).resolve().parents[2]
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=12"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def video_sources(videos: Any) -> dict[str, Any]:
    """What a checkpoint records of the videos it learned from: each file, its length and
    segments, and the reward rule and decoding the dataset was made with."""
    m = videos.manifest
    files = [
        {
            "file": shard["scene"],
            "duration_s": shard["source"].get("duration_s"),
            "segments": len(shard["segments"]),
            "frames": shard["steps"],
            "detections": shard.get("detections"),
        }
        for shard in m.get("videos", m["shards"])  # before "videos": one shard per video
    ]
    return {
        "dataset": str(videos.root),
        "files": files,
        "steps": m["steps"],
        "segments": m["tours"],
        "decoding": {k: m["config"].get(k) for k in ("fps", "size", "decoder", "crop")},
        "reward_rule": m["detections"],
    }
