"""``python -m service [--host H] [--port P]``: run the server with uvicorn."""

from __future__ import annotations

import argparse
import logging

import uvicorn

from service.app import create_app
from service.config import Settings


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
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        timeout_graceful_shutdown=10,
        # Robots and workers pause between calls (a scan, a slow step); a 5 s keep-alive races
        # with their connection pools and resets connections mid-request.
        timeout_keep_alive=settings.keep_alive_s,
    )


if __name__ == "__main__":
    main()
