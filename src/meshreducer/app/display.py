"""Running the window without a screen (tests, the README screenshot): a private Xvfb server.

A QOpenGLWidget inside a window needs a platform that composes GL widgets: Qt's ``xcb`` platform does
(on Xvfb with Mesa's GLX, llvmpipe), its ``offscreen`` platform does not ("QOpenGLWidget is not
supported on this platform"; it still renders into the widget's framebuffer, which the tests grab).
Debian packages: xvfb libgl1-mesa-dri libglx-mesa0 libx11-xcb1 libxcb-cursor0 libxcb-glx0
libxcb-icccm4 libxcb-image0 libxcb-keysyms1 libxcb-randr0 libxcb-render-util0 libxcb-shape0
libxcb-shm0 libxcb-sync1 libxcb-xfixes0 libxcb-xkb1 libxkbcommon-x11-0 libfontconfig1 fonts-dejavu-core.
When the xcb plugin cannot load, Qt aborts the process, so `xcb_usable` tries it in a child process.
"""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import sys


def xcb_usable(timeout: float = 30.0) -> bool:
    """Whether Qt's xcb platform starts on the current DISPLAY (tried in a child process)."""
    if not os.environ.get("DISPLAY"):
        return False
    env = dict(os.environ, QT_QPA_PLATFORM="xcb")
    code = "from PySide6.QtWidgets import QApplication; QApplication([])"
    try:
        done = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, timeout=timeout, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


class DisplayUnavailableError(RuntimeError):
    """Xvfb is missing or did not start."""


def start_xvfb(width: int = 1600, height: int = 1000, timeout: float = 10.0) -> tuple[subprocess.Popen, str]:
    """Start Xvfb on a free display number; it also ends when this process ends (Linux: parent-death
    signal), so a QApplication that outlives the caller never loses its server before it is destroyed."""
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        raise DisplayUnavailableError("Xvfb is not installed (Debian/Ubuntu: apt-get install xvfb)")
    read_end, write_end = os.pipe()
    try:
        proc = subprocess.Popen(
            [xvfb, "-displayfd", str(write_end), "-screen", "0", f"{width}x{height}x24", "-nolisten", "tcp"],
            pass_fds=(write_end,),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=_die_with_parent,
        )
    finally:
        os.close(write_end)
    try:
        number = _read_display_number(read_end, timeout)
    except Exception:
        proc.kill()
        proc.wait()
        raise
    finally:
        os.close(read_end)
    return proc, f":{number}"


def _die_with_parent() -> None:
    try:
        import ctypes
        import signal

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: the caller stops the server


def _read_display_number(fd: int, timeout: float) -> int:
    """Xvfb writes the display number it chose, then a newline, to the -displayfd descriptor."""
    text = b""
    while not text.endswith(b"\n"):
        ready, _, _ = select.select([fd], [], [], timeout)
        if not ready:
            raise DisplayUnavailableError(f"Xvfb did not start within {timeout:g} s")
        chunk = os.read(fd, 64)
        if not chunk:
            raise DisplayUnavailableError("Xvfb exited before choosing a display")
        text += chunk
    return int(text.strip())
