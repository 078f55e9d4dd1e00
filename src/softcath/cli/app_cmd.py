"""``softcath teleop``, ``replay`` and ``export``: the teleoperation page and its recordings."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from ..errors import InputError, check_range
from ._common import Output, add_command, add_model_arg, format_table, load_design_arg

__all__ = ["register"]

_LOOPBACK_HOSTS = ["127.0.0.1", "localhost", "::1", "[::1]"]

#: SCHED_FIFO priority of the loop's thread unless told otherwise (where Linux allows it).
DEFAULT_REALTIME_PRIORITY = 10

#: The token from the environment (an argument is visible to every user in ``ps``).
TOKEN_ENV = "SOFTCATH_TOKEN"


def register(sub) -> None:
    p = add_command(sub, "teleop", _teleop,
                    "serve the teleoperation page: a thumb-stick drives the end-effector live",
                    needs=("web",))
    p.add_argument("--backend", default="sim", metavar="NAME",
                   help="pressure back-end: sim (default), simavr or serial:PORT")
    _server_flags(p)
    p.add_argument("--record", default=None, metavar="FILE.db",
                   help="record every loop step into this SQLite file (appends a session)")
    add_model_arg(p)
    p.add_argument("--rate-hz", type=float, default=200.0, metavar="HZ",
                   help="control-loop rate in Hz (default 200)")
    p.add_argument("--method", default="model", metavar="NAME",
                   help="inverse-kinematics method of the loop (default: model)")
    p.add_argument("--silence-s", type=float, default=None, metavar="S",
                   help="vent all muscles when no page has sent anything for this long, in s "
                        "(default 1.0)")
    p.add_argument("--realtime-priority", type=int, default=DEFAULT_REALTIME_PRIORITY,
                   metavar="N",
                   help="run the loop's thread at SCHED_FIFO priority N (1-99) so that a busy "
                        f"machine cannot delay its ticks (default {DEFAULT_REALTIME_PRIORITY}; "
                        "needs root or CAP_SYS_NICE, else it runs normally and says so; "
                        "0: never)")
    p.add_argument("--closed-loop", action="store_true",
                   help="close the loop on the endoscope camera: a simulated device that is "
                        "not the model, its camera image on the page (click it to set a "
                        "target) and a toggle; sim or simavr back-end")
    p.add_argument("--mismatch", type=float, default=None, metavar="PCT",
                   help="with --closed-loop: the device's uncertain parameters drawn within "
                        "+-PCT %% of the design, muscle angles within +-PCT/3 deg (default 15)")
    p.add_argument("--seed", type=int, default=None, metavar="N",
                   help="with --closed-loop: seed of the draw and the image noise (default 0)")
    p.add_argument("--camera-fps", type=float, default=None, metavar="FPS",
                   help="with --closed-loop: camera frames a second, 30-60 (default 30)")
    p.add_argument("--image-hz", type=float, default=None, metavar="HZ",
                   help="with --closed-loop: camera images a second sent to the page, 1-30 "
                        "(default 12)")

    p = add_command(sub, "replay", _replay, "play a recording back on the teleoperation page",
                    design=False, needs=("web",))
    p.add_argument("recording", metavar="FILE.db", help="a recording made with teleop --record")
    p.add_argument("--session", type=int, default=None, metavar="ID",
                   help="session to play (default: the latest)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="playback speed, times real time (default 1)")
    p.add_argument("--once", action="store_true", help="stop at the end instead of looping")
    p.add_argument("--list", action="store_true",
                   help="list the sessions in the file and exit")
    _server_flags(p)

    p = add_command(sub, "export", _export, "write a recording out as CSV (mm, kPa)",
                    design=False)
    p.add_argument("recording", metavar="FILE.db", help="a recording made with teleop --record")
    p.add_argument("--csv", required=True, metavar="OUT.csv", help="CSV file to write")
    p.add_argument("--session", type=int, default=None, metavar="ID",
                   help="only this session (default: all)")
    p.add_argument("--backbone", action="store_true",
                   help="add the backbone polyline columns bbK_x_mm, bbK_y_mm, bbK_z_mm")
    p.add_argument("--salvage", action="store_true",
                   help="from a damaged recording, write every row that can still be read "
                        "(what cannot is counted and reported)")


def _server_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; any other needs --token)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0: any free)")
    p.add_argument("--token", default=None, metavar="T",
                   help="require this token (>= 8 characters) on every request and WebSocket "
                        f"(visible in ps: prefer --token-file or ${TOKEN_ENV})")
    p.add_argument("--token-file", default=None, metavar="FILE",
                   help="read the token from the first line of this file")
    p.add_argument("--stream-hz", type=float, default=None, metavar="HZ",
                   help="state frames per second sent to each page (default 60)")


def _resolve_token(args) -> None:
    """``args.token`` from --token, --token-file or $SOFTCATH_TOKEN (in that order)."""
    if args.token is not None and args.token_file is not None:
        raise InputError("give --token or --token-file, not both")
    if args.token_file is not None:
        path = Path(args.token_file)
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            why = getattr(exc, "strerror", None) or "not UTF-8 text"
            raise InputError(f"--token-file {str(path)!r} cannot be read: {why}") from None
        args.token = lines[0].strip() if lines else ""
        if not args.token:
            raise InputError(f"--token-file {str(path)!r} is empty; put the token on its "
                             "first line")
    elif args.token is None and os.environ.get(TOKEN_ENV):
        args.token = os.environ[TOKEN_ENV].strip()


def _check_access(args) -> list[str] | None:
    """The host rule: loopback by default; anything else only with a token."""
    from ..app.server import is_loopback

    _resolve_token(args)
    if args.token is not None and len(args.token) < 8:
        raise InputError("--token must be at least 8 characters")
    if not is_loopback(args.host):
        if args.token is None:
            raise InputError(f"--host {args.host} makes the device reachable from the network; "
                             "give --token T (at least 8 characters) as well")
        return None  # any Host header; the token guards every request
    return list(_LOOPBACK_HOSTS)


def _run(app, args, what: str, sock) -> float:
    from ..app.server import serve, url_of

    url = url_of(sock, args.host, args.token)
    sys.stdout.write(f"softcath {what}: open {url} in a browser (Ctrl-C to stop)\n")
    sys.stdout.flush()
    t0 = time.monotonic()
    try:
        serve(app, sock)
    except KeyboardInterrupt:
        # uvicorn has already shut down gracefully (the session vented and stopped) and
        # re-raises the Ctrl-C it caught; for a server that is the normal way to end.
        pass
    return time.monotonic() - t0


def _stream_hz(args) -> float:
    from ..app.server import DEFAULT_STREAM_HZ

    if args.stream_hz is None:
        return DEFAULT_STREAM_HZ
    check_range("--stream-hz", args.stream_hz, "Hz", 1.0, 500.0)
    return args.stream_hz


def _teleop(args) -> Output:
    from ..app.server import bind_socket
    from ..app.session import DEFAULT_SILENCE_S

    design = load_design_arg(args)
    check_range("--rate-hz", args.rate_hz, "Hz", 0.0, 2000.0, low_open=True)
    silence = DEFAULT_SILENCE_S if args.silence_s is None else args.silence_s
    check_range("--silence-s", silence, "s", 0.0, 60.0, low_open=True)
    allowed = _check_access(args)
    stream_hz = _stream_hz(args)
    _closed_loop_spec(args)  # bad closed-loop flags are refused before the slow start-up
    # Claim the port before the slow start-up (inverse-kinematics tables), so that a
    # port in use is reported at once.
    sock = bind_socket(args.host, args.port)
    try:
        return _teleop_serve(args, design, silence, allowed, stream_hz, sock)
    finally:
        sock.close()


def _teleop_serve(args, design, silence, allowed, stream_hz, sock) -> Output:
    from ..app.control_process import SessionProcess, SessionSpec
    from ..app.server import create_app

    # The loop, its back-end and the recording live in a process of their own: no
    # request to this one can hold the loop (softcath.app.control_process).
    rt = args.realtime_priority
    if not 0 <= rt <= 99:
        raise InputError(f"--realtime-priority {rt} is out of range; allowed 0 (never) to 99")
    session = SessionProcess(SessionSpec(design, backend=args.backend, rate_hz=args.rate_hz,
                                         method=args.method, silence_s=silence,
                                         record=args.record,
                                         loop_kwargs={"realtime_priority": rt or None,
                                                      "model": args.model},
                                         closed_loop=_closed_loop_spec(args)))
    try:
        app = create_app(session, token=args.token, allowed_hosts=allowed,
                         stream_hz=stream_hz)
        # Started before the address is printed: whoever opens it finds the loop running
        # (start-up, the pose process and the first tick, can take seconds).
        session.start()
    except BaseException:
        session.stop()
        raise
    try:
        elapsed = _run(app, args, "teleop", sock)
    finally:
        session.stop()  # no-op when the server's shutdown already stopped it
    stats = session.stats()
    data = {"backend": args.backend, "served_s": round(elapsed, 3), "steps": stats["steps"],
            "silence_vents": stats["silence_vents"],
            "stick_event_to_setpoint_ms": stats["stick_event_to_setpoint"],
            "recording": stats["recording"]}
    rows = [("back-end", args.backend), ("served (s)", round(elapsed, 1)),
            ("loop steps", stats["steps"]), ("vents on silence", stats["silence_vents"])]
    loop = stats.get("loop") or {}
    if loop.get("ticks"):
        rows.append(("loop ticks missed", f"{loop['missed']} of {loop['ticks']}"
                     + ("" if loop.get("realtime") else " (normal priority)")))
    p95 = stats["stick_event_to_setpoint"]["p95_ms"]
    if p95 is not None:
        rows.append(("stick -> set-point p95 (ms)", p95))
    camera = stats.get("camera")
    if camera:
        data["camera"] = camera
        rows.append(("camera frames", f"{camera['frames']} ({camera['late_frames']} late, "
                                      f"{camera['frames_without_tip']} without the tip)"))
    if stats.get("error"):
        code = (stats.get("control_process") or {}).get("exit_code")
        rows.append(("problem", f"{stats['error']} (exit status {code})"))
        data["error"] = stats["error"]
    rec_stats = stats.get("recording")  # the control process's final counts, after close
    if rec_stats:
        rows.append(("recorded to", str(rec_stats.get("path", args.record))))
        rows.append(("rows written", rec_stats["rows_written"]))
        rows.append(("rows dropped", rec_stats["rows_dropped"]))
        if rec_stats.get("error"):
            rows.append(("recording problem", rec_stats["error"]))
    return Output(data, format_table(rows))


def _closed_loop_spec(args):
    """The simulated device and camera of ``--closed-loop`` (None without it)."""
    from ..app.closed_loop import DEFAULT_CAMERA_FPS, DEFAULT_IMAGE_HZ, ClosedLoopSpec

    given = [flag for flag, v in (("--mismatch", args.mismatch), ("--seed", args.seed),
                                  ("--camera-fps", args.camera_fps),
                                  ("--image-hz", args.image_hz)) if v is not None]
    if not args.closed_loop:
        if given:
            raise InputError(f"{given[0]} needs --closed-loop")
        return None
    from ..extras import require

    require("vision", what="--closed-loop")  # the camera's renderer and the tip tracker
    if args.backend.partition(":")[0] not in ("sim", "simavr"):
        raise InputError(f"--closed-loop needs the sim or simavr back-end (its camera is "
                         f"simulated); got --backend {args.backend}")
    return ClosedLoopSpec(mismatch_pct=15.0 if args.mismatch is None else args.mismatch,
                          seed=0 if args.seed is None else args.seed,
                          fps=DEFAULT_CAMERA_FPS if args.camera_fps is None else args.camera_fps,
                          image_hz=DEFAULT_IMAGE_HZ if args.image_hz is None else args.image_hz,
                          model=args.model)


def _replay(args) -> Output:
    from ..store import Recording

    if args.list:
        with Recording(args.recording) as rec:
            sessions = rec.sessions()
            damage = rec.damage
        if damage:
            sys.stderr.write(f"softcath: warning: {args.recording}: {damage}\n")
        data = {"recording": args.recording, "damage": damage, "sessions": [
            {"id": s.id, "started_utc": s.started_utc, "backend": s.backend,
             "rate_hz": s.rate_hz, "steps": s.steps, "duration_s": round(s.duration_s, 3),
             "note": s.note} for s in sessions]}
        lines = [f"{'id':>4}  {'started (UTC)':20}  {'back-end':12}  {'steps':>8}  "
                 f"{'duration (s)':>12}"]
        for s in sessions:
            lines.append(f"{s.id:>4}  {s.started_utc:20}  {s.backend:12}  {s.steps:>8}  "
                         f"{s.duration_s:>12.1f}")
        return Output(data, "\n".join(lines))

    from ..app.replay import ReplaySession
    from ..app.server import bind_socket, create_app

    allowed = _check_access(args)
    stream_hz = _stream_hz(args)
    session = ReplaySession(args.recording, session_id=args.session, speed=args.speed,
                            repeat=not args.once, workspace_fn=_workspace_for)
    try:
        sock = bind_socket(args.host, args.port)
    except BaseException:
        session.stop()
        raise
    app = create_app(session, token=args.token, allowed_hosts=allowed, stream_hz=stream_hz)
    try:
        elapsed = _run(app, args, "replay", sock)
    finally:
        sock.close()
    data = {"recording": args.recording, "session_id": session.info.id,
            "steps": int(session.info.steps), "duration_s": round(session.duration_s, 3),
            "served_s": round(elapsed, 3)}
    return Output(data, format_table([("recording", args.recording),
                                      ("session", session.info.id),
                                      ("steps", session.info.steps),
                                      ("served (s)", round(elapsed, 1))]))


def _workspace_for(design):
    """The projected hexagon of a recorded design, from its inverse kinematics (or None)."""
    from ..errors import SoftcathError
    from ..inverse import get_solver

    try:
        return get_solver(design).workspace
    except SoftcathError:
        return None  # no forward model to build it from: the front view goes without it


def _export(args) -> Output:
    from ..store import export_csv

    res = export_csv(args.recording, args.csv, session_id=args.session,
                     backbone=args.backbone, salvage=args.salvage)
    data = {"recording": args.recording, "csv": str(res.path), "rows": res.rows,
            "sessions": list(res.sessions), "columns": list(res.columns),
            "rows_unreadable": res.rows_unreadable, "damage": res.damage}
    rows = [("recording", args.recording), ("csv", str(res.path)), ("rows", res.rows),
            ("sessions", ", ".join(map(str, res.sessions))), ("columns", len(res.columns))]
    if res.damage:
        sys.stderr.write(f"softcath: warning: {args.recording}: {res.damage}; "
                         f"{res.rows} readable row(s) written\n")
        rows.append(("unreadable rows", res.rows_unreadable))
    return Output(data, format_table(rows))
