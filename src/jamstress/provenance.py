"""Where a result came from: the git commit of the running jamstress (files record it beside their data)."""

import subprocess
from pathlib import Path


def git_commit() -> str:
    """The commit (``git rev-parse HEAD``) of the jamstress source that runs, or "unknown" outside a clone."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True,
                             timeout=5)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
