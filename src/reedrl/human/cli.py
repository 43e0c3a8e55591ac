"""The human-labelling commands of the ``reedrl`` CLI (``label``; ``preferences --teacher-fit``)."""

from __future__ import annotations

import secrets
import sys
from pathlib import Path

from reedrl.human.config import HumanConfig, is_loopback
from reedrl.human.server import serve


def label_command(run_dir: Path, host: str, port: int, token: str | None) -> int:
    """``reedrl label RUN_DIR``: a labelling server on a running or finished run's store, in
    the foreground (Ctrl-C stops it; answers are durable as they are given)."""
    HumanConfig(host=host, port=port, token=token or "")  # the same checks as --set human.*
    if not token and not is_loopback(host):
        token = secrets.token_urlsafe(24)

    def announce(bound_host: str, bound_port: int) -> None:
        url = f"http://{bound_host}:{bound_port}/"
        print(f"label {run_dir} at {url}" + (f"?token={token}" if token else ""), flush=True)
        print("answers are saved as they are given; Ctrl-C stops the server", file=sys.stderr, flush=True)

    serve(run_dir, host, port, token, announce=announce)
    return 0
