"""The live view: a running run watched in rerun, with the entities and the blueprint of
``hil review`` (``io_bridge.analysis.review.Recording``), from the frames the bridge publishes
(``frames.py``: every 20th tick's records, 50 Hz at 1 ms).

:func:`watch` joins the run as its operator (the credentials the run left for its user,
``registry.py``), reads the run's config and channels from the metadata at the head of its
MCAP log, and logs the frames into a rerun recording a chunk at a time (:data:`CHUNK_SECONDS`)
on a thread of its own, until the run ends; then the run's summary (status, metrics, timing)
from its log, once the log is whole.  Two viewers:

- ``spawn``: the native rerun viewer, a process of its own (on :data:`VIEWER_PORT`, where an
  open viewer is reused); it needs a display (``$DISPLAY`` or ``$WAYLAND_DISPLAY``), and
  without one :func:`watch` refuses it (:class:`HilError`) instead of waiting for a window
  that cannot open.
- ``web``: rerun's web viewer and the gRPC relay it reads from (``rerun --serve-web``, a
  process of its own) on 127.0.0.1 only, on free ports, at :attr:`Watch.url`; a browser gets
  what was logged so far when it connects.  They stay up as long as the :class:`Watch` is
  open: ``hil view`` keeps them after the run's end until Ctrl-C.

The view may drop frames (the bridge's publisher does rather than wait); :attr:`Watch.lost`
counts the gaps.  The log is the record: ``hil review LOG`` has every tick.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import quote

import zenoh

from controller_service.protocol import messages
from controller_service.protocol.access import controller_settings
from controller_service.protocol.keys import keys
from controller_service.protocol.session import LOOPBACK, free_tcp_port, open_session, zenoh_config
from io_bridge.analysis import runinfo
from io_bridge.analysis.metrics import run_with_metrics
from io_bridge.analysis.review import MAX_ROWS, Recording, recording_blueprint, summary_markdown
from io_bridge.config.plant import plant_kind
from io_bridge.config.toml import to_toml
from io_bridge.errors import HilError, LogError
from io_bridge.live import registry
from io_bridge.live.frames import EVERY, records_of
from io_bridge.live.registry import RunAccess
from io_bridge.log.reader import read_metadata
from io_bridge.log.rundata import RunData, RunReader, config_of

MODES = ("spawn", "web")
APP_ID = "hil_live"
CHUNK_SECONDS = 0.25  # s of wall clock: the frames received meanwhile go to rerun at once (a chunk costs
#: about 10 ms of the viewer's CPU whatever its length, so 4 a second keep the viewer near 4 % of a core)
CHUNK_FRAMES = 25  # frames of one chunk at most
DRAIN_SECONDS = 0.5  # s without a frame after the run's end: the last frames are in
WHOLE_TIMEOUT = 60.0  # s to wait, after the run's end, for its log to be closed (the summary reads it)
METADATA_TIMEOUT = 10.0  # s to wait for the log's config record (written as the run starts)
VIEWER_PORT = 9876  # the native viewer's (rerun's default: an open viewer is reused)
SERVER_MEMORY = "1GiB"  # the web relay's buffer for browsers that connect late; beyond, the oldest data go
SERVER_START = 30.0  # s for rerun's web viewer to listen
CLOSE_WAIT = 5.0  # s that close() waits for the watch's thread
#: s that close() waits for the recording to reach the viewer (rerun's own flush waits without
#: end for a gRPC sink that does not drain; its disconnect then waits 5 s at most)
FLUSH_WAIT = 10.0
VIEWER_NICE = 10  # the nice value of the viewer hil run --view starts
FINAL = ("COMPLETED", "ABORTED", "FAILED")
MAGIC = b"\x89MCAP0\r\n"  # a closed MCAP file ends with it


def has_display() -> bool:
    """Whether a native window can open here (X11 or Wayland)."""
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def default_mode() -> str:
    """``spawn`` (the native viewer) with a display, else ``web``."""
    return "spawn" if has_display() else "web"


def check_mode(mode: str) -> str:
    """``mode`` if this machine can show it; HilError saying why not (``spawn`` without a display)."""
    if mode not in MODES:
        raise HilError(f"view mode {mode!r}: one of {', '.join(MODES)}")
    if mode == "spawn" and not has_display():
        raise HilError("no display here ($DISPLAY and $WAYLAND_DISPLAY are unset): the native rerun viewer "
                       "cannot open a window; watch in the web viewer instead (--view web, hil view --web)")
    return mode


def _rerun_executable() -> str:
    viewer = Path(sys.executable).with_name("rerun")
    exe = str(viewer) if viewer.exists() else shutil.which("rerun")
    if exe is None:
        raise HilError("no rerun viewer found (pip install rerun-sdk)")
    return exe


def _metadata(log: Path):
    """The log's metadata once its config record is in (it is written as the run starts)."""
    deadline = time.monotonic() + METADATA_TIMEOUT
    while True:
        try:
            info = read_metadata(log)
        except OSError as exc:
            raise HilError(f"the run's log {log}: {exc.strerror or exc}") from None
        if "config" in info.metadata or time.monotonic() > deadline:
            return info, config_of(info)
        time.sleep(0.05)


def _until_listening(server: subprocess.Popen, ports, timeout: float = SERVER_START) -> None:
    """Until ``server`` accepts connections on each of ``ports`` on 127.0.0.1; HilError if it
    ends or ``timeout`` s pass first (it is ended then)."""
    deadline = time.monotonic() + timeout
    for port in ports:
        while True:
            try:
                socket.create_connection((LOOPBACK, port), timeout=1).close()
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    _end(server)
                    raise HilError(f"rerun's web viewer did not start (rerun --serve-web, port {port})") from None
                time.sleep(0.05)


def _end(server: subprocess.Popen) -> None:
    """End ``rerun --serve-web`` (the ``rerun`` command and the binary it runs: its process group):
    SIGTERM, and SIGKILL if it is still there ``CLOSE_WAIT`` s later."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(server.pid, sig)
        except ProcessLookupError:
            pass
        try:
            server.wait(timeout=CLOSE_WAIT)
            return
        except subprocess.TimeoutExpired:
            continue
    server.wait()


def _whole(log: Path) -> bool:
    """Whether the log is closed (ends with the MCAP magic)."""
    try:
        with open(log, "rb") as f:
            f.seek(-len(MAGIC), os.SEEK_END)
            return f.read() == MAGIC
    except OSError:
        return False


class Watch:
    """A live run watched in rerun (module docstring; made by :func:`watch`).  ``url``: the web
    viewer's address (``web``; None with ``spawn``), ``grpc_url`` its relay's; ``frames``
    received, ``lost`` on the way;
    ``ended``: (state, reason) once the bridge said the run ended; ``status``: the run's
    status from its log once the summary is in (:meth:`wait`)."""

    def __init__(self, access: RunAccess, mode: str):
        import rerun as rr

        check_mode(mode)
        self.access, self.mode, self.run_id = access, mode, access.run_id
        self.url: str | None = None
        self.grpc_url: str | None = None  # web: the relay the web viewer reads (rerun+http://127.0.0.1:PORT/relay)
        self._server: subprocess.Popen | None = None  # web: rerun --serve-web
        self.frames = self.lost = 0
        self.ended: tuple[str, str] | None = None
        self.status: runinfo.Status | None = None
        self.error: str | None = None  # what ended the watch early (the thread's exception)
        self._last_seq: int | None = None
        self._stop, self._done = threading.Event(), threading.Event()
        info, config = _metadata(access.log)
        self._run = RunData(info, config, plant_kind(config), stride=EVERY)
        self._session = self._join(access)
        k = keys(access.run_id)
        try:
            self._handles = [self._session.declare_subscriber(k.status, self._on_status),
                             self._session.liveliness().declare_subscriber(k.bridge, self._on_bridge, history=True)]
            self.rec = rr.RecordingStream(APP_ID, recording_id=f"{access.run_id}-live", send_properties=True)
            self._recording = Recording(self.rec, self._run)
            self._connect(rr, recording_blueprint(self._run))
            self.rec.send_recording_name(f"{access.run_id} (live)")
            self._recording.summary(self._live_summary())
            self._frames = self._session.declare_subscriber(k.view, zenoh.handlers.FifoChannel(1024))
        except BaseException:
            self._session.close()
            if self._server is not None:
                _end(self._server)
            raise
        self._thread = threading.Thread(target=self._watch, name=f"hil-view {access.run_id}", daemon=True)
        self._thread.start()

    # ---- set-up

    @staticmethod
    def _join(access: RunAccess):
        """A session on the run's link as its operator; HilError when the run refuses it."""
        try:
            return open_session(config=zenoh_config(connect=[access.endpoint],
                                                    extra=controller_settings(access.credentials)))
        except zenoh.ZError as exc:
            raise HilError(f"run {access.run_id}: the bridge at {access.endpoint} refused the link or is not "
                           f"there ({exc})") from None

    def _connect(self, rr, blueprint) -> None:
        """The recording's sink: a spawned native viewer, or rerun's web viewer and its relay
        (``rerun --serve-web``, a process of its own, which :meth:`close` ends) on 127.0.0.1."""
        if self.mode == "spawn":
            rr.spawn(port=VIEWER_PORT, connect=False, executable_path=_rerun_executable())
            self.rec.connect_grpc(f"rerun+http://{LOOPBACK}:{VIEWER_PORT}/proxy", default_blueprint=blueprint)
            return
        grpc_port, web_port = free_tcp_port(), free_tcp_port()
        self._server = subprocess.Popen([_rerun_executable(), "--serve-web", "--bind", LOOPBACK,
                                         "--port", str(grpc_port), "--web-viewer-port", str(web_port),
                                         "--server-memory-limit", SERVER_MEMORY],
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
        _until_listening(self._server, (grpc_port, web_port))
        self.grpc_url = f"rerun+http://{LOOPBACK}:{grpc_port}/relay"
        self.url = f"http://{LOOPBACK}:{web_port}/?url={quote(self.grpc_url, safe='')}"
        self.rec.connect_grpc(self.grpc_url, default_blueprint=blueprint)

    def _live_summary(self) -> str:
        """The run/summary document while the run runs (the review's once it has ended)."""
        run, cfg = self._run, self._run.config["run"]
        return "\n".join([f"# {self.run_id} (live)", "", "**Status**: running", "",
                          *runinfo.description_lines(run, runinfo.Status(False, "running", "", 0.0, 0.0, 0))[:2],
                          f"- mode `{cfg['mode']}`, duration {cfg['duration']:g} s, period {cfg['period'] * 1e3:g} ms",
                          "", "## This recording", "", f"- {self._note()}", "",
                          "## Config", "", "```toml", to_toml(run.config), "```", ""])

    def _note(self) -> str:
        rate = 1.0 / (EVERY * self._run.period)
        return (f"Live view: every {EVERY}th tick of the run ({rate:g} Hz), the 3D scene and every time series; "
                f"{self.frames} frames received, {self.lost} lost on the way. The run's log holds every tick: "
                f"`hil review {self.access.log}`.")

    # ---- zenoh's threads

    def _on_status(self, sample) -> None:
        try:
            status = messages.decode(messages.BridgeStatus, sample.payload.to_bytes())
        except messages.WireError:
            return
        state = messages.BridgeStatus.State.Name(status.state)
        if state in FINAL and self.ended is None:
            self.ended = (state.lower(), status.reason)

    def _on_bridge(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE and self.ended is None:
            self.ended = ("ended", "the bridge's session closed")

    # ---- the watch's thread

    def _watch(self) -> None:
        try:
            self._receive()
            if not self._stop.is_set():
                self._summarise()
        except Exception as exc:  # the viewer went away, a log that does not read: say so, end the watch
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self._done.set()

    def _receive(self) -> None:
        """Frames into rerun, a chunk at a time, until the run has ended and its last frames are in."""
        reader = RunReader(self._run, CHUNK_FRAMES, thin=False)
        chunk_began = last_frame = time.monotonic()
        pending = 0
        while not self._stop.is_set():
            sample = self._frames.try_recv()
            now = time.monotonic()
            if sample is not None:
                pending += self._add(reader, sample.payload.to_bytes())
                last_frame = now
            if pending and (reader.full or pending >= CHUNK_FRAMES or now - chunk_began >= CHUNK_SECONDS):
                self._log(reader.take())
                pending, chunk_began = 0, now
            if sample is None:
                if self.ended is not None and now - last_frame >= DRAIN_SECONDS:
                    break
                time.sleep(0.01)
        if pending:
            self._log(reader.take())

    def _add(self, reader: RunReader, payload: bytes) -> int:
        """One frame's records into ``reader``; 1, or 0 for a frame that does not decode."""
        try:
            seq, records = records_of(payload)
        except messages.WireError:
            return 0
        if self._last_seq is not None and seq > self._last_seq + 1:
            self.lost += seq - self._last_seq - 1
        self._last_seq = seq
        for topic, message in records:
            reader.add(topic, message)
        self.frames += 1
        return 1

    def _log(self, chunk: RunData) -> None:
        known = list(self._recording.estimates)
        self._recording.rows(chunk)
        self._recording.events(chunk)
        if self._recording.estimates != known:  # the blueprint's estimates tab, once their fields are known
            self.rec.send_blueprint(recording_blueprint(self._run, self._recording.estimates), make_active=True,
                                    make_default=True)

    def _summarise(self) -> None:
        """The run's summary from its log (as ``hil review``'s), once the log is whole or its
        bridge is gone."""
        deadline = time.monotonic() + WHOLE_TIMEOUT
        log = self.access.log
        while not _whole(log) and self.access.alive and time.monotonic() < deadline and not self._stop.is_set():
            time.sleep(0.1)
        try:
            run = run_with_metrics(log, max_rows=MAX_ROWS)
        except LogError as exc:
            self.error = str(exc)
            return
        self.status = runinfo.status_of(run)
        self._recording.summary(summary_markdown(run, self.status, [self._note(), *self._recording.legend()]))
        self.rec.flush()

    # ---- the caller's side

    def wait(self, timeout: float | None = None) -> runinfo.Status | None:
        """Until the run has ended and its summary is in (or ``timeout`` s); the run's status from
        its log (None: not yet, or the log did not read: :attr:`error`)."""
        self._done.wait(timeout)
        return self.status

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def close(self) -> None:
        """Stop watching: the session closes, the recording is flushed; a web viewer goes down."""
        self._stop.set()
        self._thread.join(CLOSE_WAIT)  # a summary being read from a long log is left to finish alone
        for handle in (*self._handles, self._frames):
            handle.undeclare()
        self._session.close()
        self.rec.flush(timeout_sec=FLUSH_WAIT)
        self.rec.disconnect()
        if self._server is not None:
            _end(self._server)

    def __enter__(self) -> "Watch":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def watch(access: RunAccess | str, mode: str | None = None) -> Watch:
    """Watch a live run in rerun (module docstring): ``access`` is the run's
    (:func:`registry.lookup`) or its id; ``mode`` ``spawn`` or ``web`` (None:
    :func:`default_mode`).  Returns at once, the frames flowing on the :class:`Watch`'s own
    thread; :meth:`Watch.wait` until the run has ended, :meth:`Watch.close` to stop."""
    if isinstance(access, str):
        access = registry.lookup(access)
    return Watch(access, mode or default_mode())


DONE = "view of "  # how the line that ends a watch begins (after the run's summary is in)


def main(run_id: str, mode: str | None = None, out=print) -> int:
    """``hil view RUN_ID``: watch the run until it ends; a web viewer then stays up until Ctrl-C
    (or until the process that started this one is gone).  Ctrl-C prints one line."""
    access = registry.lookup(run_id)
    parent = os.getppid()
    signal.signal(signal.SIGTERM, _terminated)  # ends as a Ctrl-C does, its web viewer with it, silently
    view = watch(access, mode)
    stopped = ""
    try:
        out(f"watching {run_id} in the web viewer: {view.url}" if view.url else
            f"watching {run_id} in the rerun viewer")
        sys.stdout.flush()
        view.wait()
        out(f"{DONE}{run_id}: {_ending(view)}; {view.frames} frames received, {view.lost} lost")
        if view.url:
            out(f"the web viewer stays up at {view.url}: Ctrl-C ends it")
            sys.stdout.flush()
            while os.getppid() == parent:
                time.sleep(0.2)
    except KeyboardInterrupt:
        stopped = (f"hil view: the web viewer of {run_id} is closed" if view.done else
                   f"hil view: stopped watching {run_id}" + (" (the run goes on)" if view.ended is None else ""))
    finally:
        view.close()
        if stopped:
            print(stopped, file=sys.stderr)
    return 0


def _terminated(signum, frame) -> None:
    raise SystemExit(0)


def _ending(view: Watch) -> str:
    if view.status is not None:
        return view.status.headline
    ended = view.ended or ("ended", "")
    return ended[0] + (f" ({ended[1]})" if ended[1] else "") + (f"; no summary: {view.error}" if view.error else "")


class ViewerProcess:
    """``hil view RUN_ID`` in a process of its own and a session of its own, as ``hil run
    --view`` starts it once the run's access is published: a Ctrl-C in the run's terminal ends
    the run, and the view shows it.  Its lines go to ``out`` (None: nowhere)."""

    def __init__(self, run_id: str, mode: str, out=print):
        self.mode = mode
        self.lines: list[str] = []
        self.process = subprocess.Popen([sys.executable, "-m", "io_bridge.cli", "view", run_id, f"--{mode}"],
                                        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True,
                                        start_new_session=True)
        try:  # below the run's processes wherever they share a core (its threads, made later, inherit it)
            os.setpriority(os.PRIO_PROCESS, self.process.pid, VIEWER_NICE)
        except OSError:
            pass
        self._done = threading.Event()
        self._relay = threading.Thread(target=self._read, args=(out,), name="hil-view relay", daemon=True)
        self._relay.start()

    def _read(self, out) -> None:
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))
            if out is not None:
                out(self.lines[-1])
                sys.stdout.flush()
            if line.startswith(DONE):
                self._done.set()
        self._done.set()

    def wait_until_watching(self, frames, timeout: float, interrupted=lambda: False) -> str | None:
        """Until the viewer subscribes to the run's frames (``frames``: the run's FramePublisher),
        it exits, ``interrupted()`` or ``timeout`` s pass; None when it watches, else why not."""
        deadline = time.monotonic() + timeout
        while not frames.watched:
            if self.process.poll() is not None:
                return "the viewer ended before it watched (its message above)"
            if interrupted():
                return "interrupted"
            if time.monotonic() > deadline:
                return f"the viewer is not watching after {timeout:g} s"
            time.sleep(0.02)
        return None

    def finish(self, linger: bool = True, interrupted: bool = False) -> None:
        """After the run's report: the viewer logs the run's summary (a spawning one then ends);
        a web viewer then stays up until Ctrl-C (``linger``), which it answers with its one
        line, or is ended at once.  ``interrupted``: a Ctrl-C came after the run's last tick,
        while the run still took signals as a flag (its report): it ends the viewer now, with
        its one line."""
        try:
            if interrupted:
                self.stop()
            elif linger:
                self.process.wait()
            else:
                self._done.wait(WHOLE_TIMEOUT + 30)
                self.stop(signal.SIGTERM)
        except KeyboardInterrupt:
            self.stop()
        self._relay.join(5)

    def stop(self, sig: int = signal.SIGINT) -> None:
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
