"""Where a recording goes: an .rrd file, a viewer (native, web, or one already running), the launcher's recorder.

The viewer and recorder processes started here listen on loopback only and end with this process.
Entity paths and the blueprint: mrta.run.viz.
"""

from __future__ import annotations

import atexit
import os
import shutil
import socket
import subprocess
import sys
import time
import weakref
from pathlib import Path
from urllib.parse import quote

import rerun as rr

from mrta.run.viz import APP_ID, FLUSH_TIMEOUT, LIVE_WINDOW, blueprint
from mrta.run.viz_live import flush_live

# s between a live recording's sends. Each send is one message per entity logged since, and a software-rendered
# viewer takes in a bounded number of messages per frame it draws (about one frame a second): at the SDK's 200 ms the
# robots' 10 Hz scene alone is 5 messages a second (docs/performance.md sec. 19).
LIVE_FLUSH_TICK = 1.0


def live_batcher() -> rr.ChunkBatcherConfig:
    """The batching of a live recording (a launch's processes, an embedded run's live view): LIVE_FLUSH_TICK."""
    return rr.ChunkBatcherConfig(flush_tick=LIVE_FLUSH_TICK)


def _grpc_url(url: str) -> str:
    """'host:port' or a full rerun+http URL -> the proxy URL GrpcSink wants."""
    if "://" in url:
        return url
    return f"rerun+http://{url}/proxy"


def viewer_reachable(url: str, timeout: float = 1.0) -> bool:
    """Whether something listens at a viewer URL's host and port ('host:port' or rerun+http://host:port/...)."""
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(_grpc_url(url))
        host, port = parts.hostname, parts.port
    except ValueError:
        return False
    if not host or not port:
        return False
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


_SERVERS: list = []  # web-viewer server processes started here (ended at exit)
_SERVED: weakref.WeakSet = weakref.WeakSet()  # recordings streaming to them (flushed first)


def _rerun_cli() -> str | None:
    """The viewer binary itself (not the `rerun` wrapper script, whose child would outlive a terminate)."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun")


def _port_free(port: int) -> bool:
    """Whether a listener could bind 127.0.0.1:port now (nothing listens there)."""
    with socket.socket() as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _wait_port(port: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            sock.settimeout(0.2)
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False


def stop_web_viewers() -> None:
    """End the web-viewer processes `start_web_viewer` started (also run at exit)."""
    for rec in list(_SERVED):
        try:
            rec.flush(timeout_sec=5.0)
            rec.disconnect()
        except Exception:
            pass
    while _SERVERS:
        proc = _SERVERS.pop()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()


atexit.register(stop_web_viewers)


def start_web_viewer(grpc_port: int = 9876, web_port: int = 9090, timeout: float = 20.0) -> str:
    """Start a gRPC server and the web viewer on loopback (a `rerun --serve-web --bind 127.0.0.1`
    process, ended when this process exits); returns the gRPC proxy URL to log to.

    (`rr.serve_web_viewer` in 0.41 always binds all interfaces; the CLI's --bind does not.)
    """
    cli = _rerun_cli()
    if cli is None:
        raise RuntimeError("the rerun executable is not installed (pip install rerun-sdk)")
    busy = [str(p) for p in (grpc_port, web_port) if not _port_free(p)]
    if busy:  # else the new server fails to bind and the port answers for another launch's viewer
        from mrta.errors import UserError

        raise UserError(
            f"127.0.0.1:{' and :'.join(busy)} already in use (another launch's viewer?): give this one "
            "--grpc-port and --web-port of its own, or stream to that viewer with --rerun-url"
        )
    env = dict(os.environ, RERUN_APP_ONLY="true")
    proc = subprocess.Popen(
        [cli, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port), "--web-viewer-port", str(web_port)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    _SERVERS.append(proc)
    if not _wait_port(grpc_port, timeout) or proc.poll() is not None:
        stop_web_viewers()
        raise RuntimeError(f"the rerun web viewer did not start on 127.0.0.1:{grpc_port} / :{web_port}")
    url = _grpc_url(f"127.0.0.1:{grpc_port}")
    print(f"rerun web viewer: http://127.0.0.1:{web_port}/?url={quote(url, safe='')}", file=sys.stderr)
    return url


def start_recorder(path, port: int, timeout: float = 20.0) -> tuple[subprocess.Popen, str]:
    """A `rerun --save PATH` process on loopback: every process of a launch streams to it, and it writes
    their merged recording to PATH. Returns (process, gRPC URL); end it with `stop_recorder`."""
    cli = _rerun_cli()
    if cli is None:
        raise RuntimeError("the rerun executable is not installed (pip install rerun-sdk)")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [cli, "--save", str(path), "--bind", "127.0.0.1", "--port", str(port)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, RERUN_APP_ONLY="true"),
    )
    if not _wait_port(port, timeout) or proc.poll() is not None:
        proc.kill()
        raise RuntimeError(f"the rerun recorder did not start on 127.0.0.1:{port}")
    return proc, _grpc_url(f"127.0.0.1:{port}")


def stop_recorder(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    """SIGINT, so the recorder writes out what it received, then wait (kill after `timeout`)."""
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def open_recording(
    recording_id=None,
    save_path=None,
    serve_web=False,
    web_port=None,
    spawn=False,
    connect_url=None,
    scenario=None,
    grpc_port=None,
    live: bool = False,
) -> rr.RecordingStream:
    """A RecordingStream (not the global one) with application id "mrta", its sinks and the blueprint.

    save_path: write an .rrd; serve_web: a gRPC server and the web viewer, both on loopback
    (gRPC on grpc_port, default 9876, or 9877 when spawning too; web on web_port, default 9090;
    the URL to open is printed to stderr); spawn: start the native viewer and stream to it;
    connect_url: stream to a running viewer or server ("host:port" or
    "rerun+http://host:port/proxy"), or to each of a list of them; live: a live view's blueprint (its plots show
    the last LIVE_WINDOW s) and batching (`live_batcher`), else a finished run's (all of it). All sinks are
    attached before anything is logged (data logged earlier would not reach a file sink). Without any sink the data stays buffered in memory.
    """
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id, batcher_config=live_batcher() if live else None)
    bp = blueprint(scenario, LIVE_WINDOW if live else None)
    sinks: list = []
    if save_path is not None:
        Path(save_path).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save_path)))
    if spawn:
        rr.spawn(port=9876, connect=False)
        sinks.append(rr.GrpcSink(_grpc_url("127.0.0.1:9876")))
    if serve_web:
        sinks.append(rr.GrpcSink(start_web_viewer(grpc_port or (9877 if spawn else 9876), web_port or 9090)))
    for url in [connect_url] if isinstance(connect_url, str) else list(connect_url or ()):
        sinks.append(rr.GrpcSink(_grpc_url(url)))
    if sinks:
        rec.set_sinks(*sinks)
    if serve_web:
        _SERVED.add(rec)
    rec.send_blueprint(bp)
    return rec


def send_blueprint_first(url: str, scenario, recording_id: str | None) -> None:
    """The designed layout to a viewer the moment it is up, before any process logs: a viewer opened early
    would otherwise lay the first entities it sees out in its own automatic grid."""
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    rec.set_sinks(rr.GrpcSink(_grpc_url(url)))
    rec.send_blueprint(blueprint(scenario, LIVE_WINDOW))
    rec.flush(timeout_sec=FLUSH_TIMEOUT)
    rec.disconnect()


def close_recording(rec: rr.RecordingStream) -> None:
    """Flush (FLUSH_TIMEOUT at most: a viewer that is gone never holds a run's end) and detach every sink
    (finishes an .rrd file's footer)."""
    flush_live(rec)
    rec.flush(timeout_sec=FLUSH_TIMEOUT)
    rec.disconnect()
