"""``python -m service [--host H] [--port P]``: run the server with uvicorn.

On SIGTERM the server stops accepting connections at once, lets in-flight requests finish for
up to ``VLV_SHUTDOWN_GRACE_S`` (then cancels them), runs the app's shutdown (batcher, session
store) and exits with status 0. Unusable settings (API keys, session store) exit with status 1
and a one-line reason.
"""

from __future__ import annotations

import argparse
import signal
import sys
from types import FrameType

import uvicorn

from service.app import create_app
from service.config import Settings
from service.logs import configure_logging


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m service",
        description="Serve the VLV semantic-navigation API. Settings come from VLV_* variables.",
    )
    parser.add_argument("--host", help="interface to bind (VLV_HOST, default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="TCP port (VLV_PORT, default 8000)")
    parser.add_argument("--checkpoint", help="Q-network checkpoint (VLV_CHECKPOINT)")
    parser.add_argument("--runtime", choices=["torch", "onnx"], help="model runtime (VLV_RUNTIME)")
    args = parser.parse_args(argv)
    overrides = {k: v for k, v in vars(args).items() if v is not None}
    settings = Settings(**overrides)
    configure_logging(settings)
    try:
        app = create_app(settings)
    except ValueError as exc:
        sys.exit(f"python -m service: {exc}")
    # uvicorn catches SIGTERM, shuts down gracefully, then raises the signal again under the
    # handler that was there before it: this one, so a clean shutdown exits 0, not -SIGTERM.
    signal.signal(signal.SIGTERM, _exit_cleanly)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        log_config=None,  # configure_logging's handler serves uvicorn's loggers too
        access_log=False,  # ours (service.access) logs route templates, not raw paths
        timeout_graceful_shutdown=settings.shutdown_grace_s,
        # Robots and workers pause between calls (a scan, a slow step); a 5 s keep-alive races
        # with their connection pools and resets connections mid-request.
        timeout_keep_alive=settings.keep_alive_s,
    )


def _exit_cleanly(signum: int, frame: FrameType | None) -> None:
    sys.exit(0)


if __name__ == "__main__":
    main()
