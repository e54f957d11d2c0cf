"""Opening a recording in rerun's viewer: in a window, in the browser, or headless for pictures.

``p3p view DIR`` opens ``DIR/run.rrd`` in a window (it needs a display); ``--web`` serves rerun's
web viewer on a local port instead; ``--screenshot OUT.png`` runs the real viewer headless and
saves a picture of it, as the report (:func:`eval.report.write_report`) and the tests do.

The headless viewer renders on the CPU through Mesa's software Vulkan driver (Debian package
``mesa-vulkan-drivers``) when there is no GPU; without any Vulkan adapter it cannot start, and
:func:`headless_unavailable` says so, with the fix.
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .errors import EvalError
from .rerun_log import RRD_NAME

#: Where the Vulkan loader looks for drivers (ICD manifests), unless VK_ICD_FILENAMES is set.
VULKAN_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d",
                   "/usr/local/share/vulkan/icd.d")
VULKAN_FIX = ("install Mesa's software Vulkan driver (Debian/Ubuntu: apt-get install "
              "mesa-vulkan-drivers, or ./dev.sh setup as root)")
DEFAULT_SIZE = (1600, 1000)
WEB_PORT = 9090
GRPC_PORT = 9876             # rerun's own server, which the web page connects to


def recording_path(target) -> Path:
    """``target`` itself when it is a .rrd file, else ``target/run.rrd``."""
    p = Path(target)
    return p if p.suffix == ".rrd" else p / RRD_NAME


def existing_recording(target) -> Path:
    rrd = recording_path(target)
    if not rrd.is_file():
        raise EvalError(f"{rrd} does not exist; write it with p3p log {rrd.parent}")
    return rrd


def display_available() -> bool:
    """Whether a window can be opened: on Linux, an X11 or Wayland display must be set."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def viewer_command(rrd: Path) -> list[str]:
    """The rerun viewer shipped with the installed rerun-sdk, opening ``rrd``."""
    return [sys.executable, "-m", "rerun", str(rrd)]


def web_command(rrd: Path, port: int = WEB_PORT) -> list[str]:
    """rerun's web viewer serving ``rrd`` on http://127.0.0.1:``port`` (no browser opened)."""
    return [sys.executable, "-m", "rerun", str(rrd), "--serve-web", "--web-viewer-port",
            str(port), "--bind", "127.0.0.1"]


def view_recording(target) -> int:
    """Open ``target`` (a dataset folder or a .rrd) in the rerun viewer and wait for it to close.

    Raises :class:`EvalError` when there is no recording yet or no display to open it on.
    """
    rrd = existing_recording(target)
    if not display_available():
        raise EvalError(f"no display here (DISPLAY and WAYLAND_DISPLAY are unset); use p3p view "
                        f"{target} --screenshot OUT.png for a picture, or --web for rerun's web "
                        "viewer on a local port")
    return subprocess.call(viewer_command(rrd))


def serve_web(target, port: int = WEB_PORT) -> int:
    """Serve ``target``'s recording with rerun's web viewer until interrupted."""
    rrd = existing_recording(target)
    print(f"serving {rrd} with rerun's web viewer at http://127.0.0.1:{port} (Ctrl-C stops); "
          f"the page reads the data from rerun's server on port {GRPC_PORT}: from another "
          f"machine, forward both (ssh -L {port}:127.0.0.1:{port} -L {GRPC_PORT}:127.0.0.1:"
          f"{GRPC_PORT} this-host) and open the link rerun prints", flush=True)
    return subprocess.call(web_command(rrd, port))


# -- the headless viewer ------------------------------------------------------------------------
def vulkan_drivers() -> list[str]:
    """The Vulkan drivers' manifests the loader would find (VK_ICD_FILENAMES, else the system's
    ICD folders)."""
    listed = os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES")
    if listed:
        return [p for p in listed.split(os.pathsep) if os.path.isfile(p)]
    return sorted(p for d in VULKAN_ICD_DIRS for p in glob.glob(os.path.join(d, "*.json")))


def rerun_executable() -> str | None:
    """The ``rerun`` executable of this Python's rerun-sdk (beside the interpreter), else PATH's."""
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.is_file() else shutil.which("rerun")


def headless_unavailable() -> str | None:
    """Why the headless viewer cannot run here, with the fix; None when it can."""
    if rerun_executable() is None:
        return "the rerun executable is missing; reinstall the project (pip install -e .)"
    if not vulkan_drivers():
        return (f"no Vulkan adapter (no driver manifest in {', '.join(VULKAN_ICD_DIRS)}): "
                f"{VULKAN_FIX}")
    return None


def parse_size(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. ``1600x1000``) as (width, height), each 200 to 8192 pixels."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m or not all(200 <= int(v) <= 8192 for v in m.groups()):
        raise EvalError(f"--size must be WIDTHxHEIGHT with each 200 to 8192 pixels, e.g. "
                        f"1600x1000; got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _quiet_environment():
    """The viewer's own log lines off stderr, and an XDG_RUNTIME_DIR it can write to."""
    saved = {k: os.environ.get(k) for k in ("RUST_LOG", "XDG_RUNTIME_DIR")}
    runtime = None
    os.environ.setdefault("RUST_LOG", "error")
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if not xdg or not os.access(xdg, os.W_OK):
        runtime = tempfile.mkdtemp(prefix="p3p-viewer-")
        os.environ["XDG_RUNTIME_DIR"] = runtime
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if runtime:
            shutil.rmtree(runtime, ignore_errors=True)


class HeadlessViewer:
    """The real rerun viewer, headless, driven from Python: open a recording, move the time
    cursor, take screenshots of the whole viewer or of one view (PNG bytes).

    Use as a context manager; raises :class:`EvalError` (with the fix) where it cannot run.
    """

    def __init__(self, size: tuple[int, int] = DEFAULT_SIZE, timeout_s: float = 60.0):
        self.size = size
        self.timeout_s = float(timeout_s)
        self._viewer = None
        self._env = None

    def __enter__(self) -> "HeadlessViewer":
        import rerun as rr

        reason = headless_unavailable()
        if reason:
            raise EvalError(f"the headless viewer cannot run here: {reason}")
        self._env = _quiet_environment()
        self._env.__enter__()
        try:
            self._viewer = rr.Viewer.spawn(
                headless=True, hide_welcome_screen=True, port=_free_port(),
                executable_path=rerun_executable(),
                extra_args=["--window-size", f"{self.size[0]}x{self.size[1]}"])
        except Exception as exc:
            self._env.__exit__(None, None, None)
            raise EvalError(f"the headless viewer did not start ({exc}); {VULKAN_FIX}") from None
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._viewer is not None:
            with contextlib.suppress(Exception):
                self._viewer.quit()
            self._viewer = None
        if self._env is not None:
            self._env.__exit__(None, None, None)
            self._env = None

    @property
    def viewer(self):
        return self._viewer

    def open(self, rrd) -> float:
        """Open ``rrd`` and wait until the viewer has loaded it; returns the seconds it took."""
        t0 = time.perf_counter()
        try:
            self._viewer.open(str(Path(rrd).resolve()))
        except (ConnectionError, RuntimeError, TimeoutError) as exc:
            raise EvalError(f"the headless viewer did not answer ({str(exc).splitlines()[0]}); "
                            f"if it found no graphics adapter: {VULKAN_FIX}") from None
        while True:
            state = self._viewer.get_state()
            rec = next((r for r in state.recordings if r.store_id == state.active_recording),
                       None)
            if (not state.loading and rec is not None
                    and any(t.name == "frame" and t.end is not None for t in rec.timelines)):
                return time.perf_counter() - t0
            if time.perf_counter() - t0 > self.timeout_s:
                raise EvalError(f"the viewer had not loaded {rrd} after {self.timeout_s:.0f} s")
            time.sleep(0.1)

    def frames(self) -> tuple[int, int]:
        """The first and last frame of the active recording."""
        state = self._viewer.get_state()
        for rec in state.recordings:
            if rec.store_id == state.active_recording:
                for t in rec.timelines:
                    if t.name == "frame":
                        return int(t.start), int(t.end)
        raise EvalError("the recording has no frame timeline")

    def views(self) -> dict[str, object]:
        """{name: view id} of the blueprint's views."""
        return {v.name: v.view_id for v in self._viewer.get_state().views}

    def view_id(self, name: str):
        """The id of the view called ``name`` (or whose name starts with it, any case)."""
        views = self.views()
        if name in views:
            return views[name]
        hits = [v for v in views if v.lower().startswith(name.lower())]
        if len(hits) != 1:
            raise EvalError(f"no single view named {name!r}; the views are: "
                            + "; ".join(sorted(views)))
        return views[hits[0]]

    def show_frame(self, frame: int) -> None:
        """Put the time cursor on ``frame`` and pause."""
        self._viewer.set_time("frame", sequence=int(frame), play_state="paused")

    def screenshot(self, view=None, settle_tries: int = 20) -> bytes:
        """A PNG of the whole viewer, or of the view with id ``view``, once what it shows has
        settled (two successive pictures alike, or ``settle_tries`` taken)."""
        last, taken, t0 = None, 0, time.perf_counter()
        while taken < settle_tries:
            try:
                png = self._viewer.take_screenshot(view)
            except (ConnectionError, RuntimeError) as exc:
                # a view is known to the viewer only once it has been laid out and painted
                if "not found" in str(exc).lower() and time.perf_counter() - t0 < 10.0:
                    time.sleep(0.3)
                    continue
                raise EvalError(f"the viewer took no screenshot: {str(exc).splitlines()[0]}"
                                ) from None
            taken += 1
            if png == last:
                break
            last = png
            time.sleep(0.15)
        return last


def save_screenshot(target, out, frame: int | None = None, view: str | None = None,
                    size: tuple[int, int] = DEFAULT_SIZE) -> dict:
    """``p3p view DIR --screenshot OUT.png``: a picture of the recording in the real viewer, at
    ``frame`` (default: the last), of the view named ``view`` (default: the whole viewer).
    Returns {"path", "frame", "load_s", "screenshot_s"}."""
    rrd = existing_recording(target)
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise EvalError(f"the screenshot is written as PNG: name it *.png, not {out.name}")
    out.parent.mkdir(parents=True, exist_ok=True)
    with HeadlessViewer(size) as v:
        load_s = v.open(rrd)
        first, last = v.frames()
        frame = last if frame is None else int(frame)
        if not first <= frame <= last:
            raise EvalError(f"--frame {frame} is outside the recording's frames {first}-{last}")
        view_id = None if view is None else v.view_id(view)
        t0 = time.perf_counter()
        v.show_frame(frame)
        png = v.screenshot(view_id)
        shot_s = time.perf_counter() - t0
    out.write_bytes(png)
    return {"path": out, "frame": frame, "load_s": load_s, "screenshot_s": shot_s}
