"""Make docs/screenshot.png for the README: the viewer with the goblin loaded, animated and reduced.

    python tools/screenshot.py [--corpus ../shared/corpus] [-o docs/screenshot.png] [--percent 30]

Runs the real window on a private Xvfb server (Qt's xcb platform + GLX, Mesa llvmpipe), so it works
on a machine without a screen; needs Xvfb and Qt's xcb libraries (see meshreducer/app/display.py). Recent files go to a temporary
settings file, not to the user's.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--corpus",
        type=Path,
        default=Path(os.environ.get("MESHREDUCER_CORPUS", ROOT.parent / "shared" / "corpus")),
    )
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "screenshot.png")
    parser.add_argument("--percent", type=int, default=30, help="reduction slider value")
    parser.add_argument("--frame", type=float, default=100.0, help="animation frame (it plays on ~2.5 s)")
    parser.add_argument("--size", default="1280x800", help="window size WxH")
    parser.add_argument("--mode", default="both", choices=["textured", "wireframe", "both"])
    parser.add_argument("--compare", default="both", choices=["result", "original", "both"])
    parser.add_argument("--bones", action="store_true", help="draw the skeleton over the model")
    args = parser.parse_args(argv)

    reference = args.corpus / "source-goblin" / "Goblin_Reference.smd"
    animation = args.corpus / "source-goblin" / "Goblin_Anim.smd"
    if not reference.is_file():
        print(f"screenshot: {reference} not found (give --corpus)", file=sys.stderr)
        return 2
    width, height = (int(v) for v in args.size.lower().split("x"))

    from meshreducer.app.display import start_xvfb, xcb_usable

    # the server ends with this process, after the QApplication that uses it
    _, os.environ["DISPLAY"] = start_xvfb(width + 200, height + 200)
    with tempfile.TemporaryDirectory() as tmp:
        if not xcb_usable():
            print(
                "screenshot: Qt's xcb platform does not start (missing libxcb-* packages?)", file=sys.stderr
            )
            return 1
        os.environ["QT_QPA_PLATFORM"] = "xcb"
        return _shoot(reference, animation, args, width, height, Path(tmp))


def _shoot(reference: Path, animation: Path, args, width: int, height: int, tmp: Path) -> int:
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from meshreducer.app.gl_view import configure_default_format
    from meshreducer.app.main_window import MainWindow

    configure_default_format()
    app = QApplication(sys.argv[:1])
    settings = QSettings(str(tmp / "settings.ini"), QSettings.Format.IniFormat)
    window = MainWindow(settings=settings)
    errors: list[str] = []
    window.show_error = lambda title, message: errors.append(f"{title}: {message}")
    window.resize(width, height)
    window.show()
    _pump(app, 0.5)
    if not window.view.gl_ready:
        print(f"screenshot: no OpenGL in the view: {window.view.gl_error}", file=sys.stderr)
        return 1
    state = window.state
    if not window.open_path(reference, [animation]):
        print(f"screenshot: {errors}", file=sys.stderr)
        return 1
    state.set_mode(args.mode)
    state.set_show_bones(args.bones)
    state.set_reduction(args.percent)
    state.reduce()
    deadline = time.monotonic() + 300
    while state.busy and time.monotonic() < deadline:
        _pump(app, 0.05)
    if state.result is None:
        print(f"screenshot: the reduction did not finish {errors}", file=sys.stderr)
        return 1
    state.set_compare(args.compare)
    state.set_frame(args.frame)
    _pump(app, 2.5)  # playing, so that the fps counter in the status bar shows the drawing rate
    state.set_playing(False)
    _pump(app, 0.2)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    if not window.grab().save(str(args.output)):
        print(f"screenshot: cannot write {args.output}", file=sys.stderr)
        return 1
    m = state.result.mesh
    print(
        f"wrote {args.output} ({width}x{height}): {state.original.mesh.triangle_count:,} -> "
        f"{m.triangle_count:,} triangles, frame {args.frame:g}, {window.view.fps:.0f} fps, "
        f"{window.view.draw_ms:.1f} ms per draw"
    )
    window.close()
    return 0


def _pump(app, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        app.processEvents()
        time.sleep(0.005)


if __name__ == "__main__":
    sys.exit(main())
