"""Look at a baked asset in a browser: the three.js viewer of tools/viewer/ on localhost.

    python tools/view.py baked.glb
        serves the viewer and the asset on 127.0.0.1, prints the address, runs until Ctrl-C
    python tools/view.py baked.glb --screenshot shot.png --eye X Y Z --target X Y Z
        renders one frame in headless Chromium, writes it as PNG and exits
    python tools/view.py a.glb b.glb --check
        loads each asset with three.js's GLTFLoader (and the viewer's MOZ_lightmap plugin) in
        headless Chromium and prints, as JSON, every mesh it built: material, lightMap and
        its UV channel, UV sets

The viewer needs its npm packages (`npm ci` in tools/viewer, from the committed lock file);
screenshots and checks need Chromium (Debian's `chromium` package, or $BAKER_CHROMIUM), which
runs headless with WebGL on SwiftShader, the CPU renderer, so no GPU is needed.
Exit codes: 0 success; 2 a missing file or tool, a page error or a time-out (one line on stderr).
"""

from __future__ import annotations

import argparse
import contextlib
import http.server
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import urllib.parse
from pathlib import Path

VIEWER = Path(__file__).resolve().parent / "viewer"
# Headless, no network beyond localhost, a fresh profile; WebGL on SwiftShader.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars", "--mute-audio"]
TIMEOUT_S = 180.0


class ViewerError(Exception):
    """The viewer could not run, with a message a user can act on."""


def viewer_missing() -> str | None:
    """Why the viewer's files cannot be served, or None."""
    if not (VIEWER / "node_modules" / "three" / "build" / "three.module.js").is_file():
        return f"{VIEWER / 'node_modules'} lacks three.js: run `npm ci` in {VIEWER}"
    return None


def chromium_path() -> str | None:
    """$BAKER_CHROMIUM if it names a program, else Debian's chromium; None where there is none."""
    named = os.environ.get("BAKER_CHROMIUM")
    if named:
        return shutil.which(named)
    return shutil.which("chromium") or shutil.which("chromium-browser")


class _Handler(http.server.SimpleHTTPRequestHandler):
    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map, ".js": "text/javascript",
                      ".mjs": "text/javascript", ".glb": "model/gltf-binary", ".wasm": "application/wasm"}

    def __init__(self, *args, server_state, **kwargs):
        self.state = server_state
        super().__init__(*args, directory=str(VIEWER), **kwargs)

    def translate_path(self, path):
        parts = urllib.parse.unquote(urllib.parse.urlsplit(path).path).split("/")
        if len(parts) >= 4 and parts[1] == "models" and parts[2].isdigit():  # /models/<i>/<name>
            index = int(parts[2])
            if index < len(self.state["models"]):
                return str(self.state["models"][index])
        return super().translate_path(path)

    def do_POST(self):  # noqa: N802 (http.server's naming)
        length = int(self.headers.get("Content-Length", 0))
        body = self.rfile.read(length)
        kind = urllib.parse.urlsplit(self.path).path.rsplit("/", 1)[-1]
        self.send_response(204)
        self.end_headers()
        self.state["reports"].put((kind, body))

    def end_headers(self):
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def log_message(self, format, *args):  # quiet: the page reports what matters
        pass


@contextlib.contextmanager
def serve(models: list[Path], port: int = 0):
    """Serve the viewer and `models` on 127.0.0.1; yields (base URL, model URLs, reports queue)."""
    missing = viewer_missing()
    if missing:
        raise ViewerError(missing)
    for model in models:
        if not model.is_file():
            raise ViewerError(f"{model}: no such file")
    state = {"models": [m.resolve() for m in models], "reports": queue.Queue()}
    try:
        server = http.server.ThreadingHTTPServer(
            ("127.0.0.1", port), lambda *a, **k: _Handler(*a, server_state=state, **k))
    except OSError as exc:
        raise ViewerError(f"cannot serve on 127.0.0.1:{port} ({exc.strerror})") from None
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{server.server_address[1]}/"
    urls = [f"models/{i}/{urllib.parse.quote(m.name)}" for i, m in enumerate(models)]
    try:
        yield base, urls, state["reports"]
    finally:
        server.shutdown()
        server.server_close()


def run_page(models: list[Path], query: dict, wanted: str, size: int = 512, timeout: float = TIMEOUT_S) -> bytes:
    """Open the viewer with `query` in headless Chromium and return the body of its report
    `wanted` ("screenshot" or "check"); a page error or a time-out is a ViewerError."""
    chromium = chromium_path()
    if chromium is None:
        raise ViewerError("Chromium is not installed (Debian: apt-get install chromium; or set BAKER_CHROMIUM)")
    with serve(models) as (base, urls, reports), tempfile.TemporaryDirectory(prefix="baker-chromium-") as profile:
        query = dict(query)
        if "model" in query:
            query["model"] = urls[query["model"]]
        if "models" in query:
            query["models"] = ",".join(urls[i] for i in query["models"])
        url = base + "index.html?" + urllib.parse.urlencode(query)
        command = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={size},{size}", url]
        log = Path(profile) / "chromium.log"
        with open(log, "wb") as log_file:
            # Its own process group, so its helper processes end with it.
            process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log_file, stderr=log_file,
                                       start_new_session=True)
        try:
            while True:
                try:
                    kind, body = reports.get(timeout=timeout)
                except queue.Empty:
                    raise ViewerError(f"the viewer did not answer within {timeout:.0f} s "
                                      f"({_last_line(log) or 'Chromium said nothing'})") from None
                if kind == "error":
                    message = " ".join(str(json.loads(body)["message"]).split())  # one line
                    raise ViewerError(f"the viewer failed: {message}")
                if kind == wanted:
                    return body
        finally:
            _stop(process)


def _stop(process: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def _last_line(path: Path) -> str:
    lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()] if path.exists() else []
    return lines[-1][:200] if lines else ""


def screenshot(model: Path, out: Path, eye, target, size: int = 512, fov: float = 60.0,
               exposure: float | None = None, lightmap: bool = True, shading: str = "exact",
               timeout: float = TIMEOUT_S) -> Path:
    """Render one size x size frame of `model` from `eye` towards `target` into `out` (PNG)."""
    query = {"mode": "screenshot", "model": 0, "size": size, "fov": fov, "shading": shading,
             "eye": ",".join(map(repr, map(float, eye))), "target": ",".join(map(repr, map(float, target))),
             "lightmap": "on" if lightmap else "off"}
    if exposure is not None:
        query["exposure"] = exposure
    png = run_page([model], query, "screenshot", size=size, timeout=timeout)
    if not png.startswith(b"\x89PNG"):
        raise ViewerError("the viewer's screenshot is not a PNG")
    out.write_bytes(png)
    return out


def check(models: list[Path], timeout: float = TIMEOUT_S) -> list[dict]:
    """What three.js's GLTFLoader built from each model (see main.js `describe`)."""
    body = run_page(models, {"mode": "check", "models": list(range(len(models)))}, "check", timeout=timeout)
    return json.loads(body)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", type=Path, nargs="+", help="baked .glb files (one, except with --check)")
    parser.add_argument("--screenshot", type=Path, help="render one frame into this PNG and exit")
    parser.add_argument("--check", action="store_true", help="print what GLTFLoader built, as JSON, and exit")
    parser.add_argument("--eye", type=float, nargs=3, help="camera position (default: framing the asset)")
    parser.add_argument("--target", type=float, nargs=3, help="point the camera looks at")
    parser.add_argument("--size", type=int, default=512, help="screenshot width and height in pixels (512)")
    parser.add_argument("--fov", type=float, default=60.0, help="vertical field of view in degrees (60)")
    parser.add_argument("--exposure", type=float, help="default: the bake's (extras.baker.exposure)")
    parser.add_argument("--lightmap-off", action="store_true", help="start with the lightmap off")
    parser.add_argument("--shading", choices=("exact", "standard"), default="exact",
                        help="exact: Lambert, albedo / pi x E (default); standard: three.js PBR")
    parser.add_argument("--port", type=int, default=0, help="port to serve on (default: a free one)")
    parser.add_argument("--timeout", type=float, default=TIMEOUT_S, help="seconds to wait for the browser")
    args = parser.parse_args(argv)
    try:
        if args.check:
            print(json.dumps(check(args.models, args.timeout), indent=1))
            return 0
        if len(args.models) != 1:
            raise ViewerError("give one .glb to view or screenshot (several only with --check)")
        if args.screenshot:
            if args.eye is None or args.target is None:
                raise ViewerError("--screenshot needs --eye X Y Z and --target X Y Z")
            screenshot(args.models[0], args.screenshot, args.eye, args.target, args.size, args.fov,
                       args.exposure, not args.lightmap_off, args.shading, args.timeout)
            print(args.screenshot)
            return 0
        query = {"model": None, "shading": args.shading}
        if args.eye is not None:
            query["eye"] = ",".join(map(str, args.eye))
        if args.target is not None:
            query["target"] = ",".join(map(str, args.target))
        if args.exposure is not None:
            query["exposure"] = args.exposure
        if args.lightmap_off:
            query["lightmap"] = "off"
        with serve(args.models, args.port) as (base, urls, _):
            query["model"] = urls[0]
            print(f"{base}index.html?{urllib.parse.urlencode(query)}", flush=True)
            print("view.py: serving until Ctrl-C", file=sys.stderr)
            with contextlib.suppress(KeyboardInterrupt):
                threading.Event().wait()
        return 0
    except ViewerError as exc:
        print(f"view.py: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
