"""`import client` must stay light enough for a robot: no torch, no fastapi, no service."""

from __future__ import annotations

import subprocess
import sys


def test_client_imports_no_torch_fastapi_or_service() -> None:
    code = (
        "import sys, client, client.mapping, client.wire, client.grid\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('torch', 'fastapi', 'starlette', 'service', 'uvicorn'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == "", f"client imported {out.stdout.strip()}"
