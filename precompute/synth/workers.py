"""Render worker processes that end with their parent: killed (even by SIGKILL), the parent leaves no
worker rendering on with init as its parent."""

from __future__ import annotations

import os
import threading
import time


def exit_with_parent(parent_pid: int, poll_seconds: float = 0.5) -> None:
    """A pool initializer: a daemon thread ends this process (os._exit) once `parent_pid` is no longer
    its parent."""
    def watch():
        while os.getppid() == parent_pid:
            time.sleep(poll_seconds)
        os._exit(1)
    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
