"""The mode a new file gets from the process umask (``tempfile.mkstemp`` creates files 0600 whatever it is)."""

import os


def umask_file_mode() -> int:
    """0o666 with the bits of the current umask cleared: what ``open(path, "w")`` would give a new file."""
    mask = os.umask(0o022)  # reading the umask means setting it; put it back at once
    os.umask(mask)
    return 0o666 & ~mask
