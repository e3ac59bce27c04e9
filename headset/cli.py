"""``vvcast replay TRACE --url URL``: the fake headset (headset/) on the command line.

Exit codes: 0 done; 1 the replay ran but the server ended it early (its JSON is written, marked partial) or an
output could not be written; 2 bad arguments, a bad trace file or an output path that cannot be written (said before
connecting); 3 the server could not be reached, refused the session or the video never connected; 130 stopped by
Ctrl-C (what was measured so far is written, marked partial).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

from server.cli_common import (
    UsageError,
    add_quiet,
    check_output_dir,
    check_output_file,
    client_ssl_context,
    non_negative_float,
    number,
    on_terminal,
    positive_float,
    positive_int,
    print_error,
)
from server.protocol.constants import CODECS, EYE_HEIGHT_M

PROG = "vvcast replay"


def _scale(text: str) -> float:
    """``--scale``: a number in hello.scale's range (docs/protocol.md)."""
    from server.protocol.client_messages import MIN_SCALE

    value = number(float)(text)
    if not MIN_SCALE <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text} is not in {MIN_SCALE:g}..1")
    return float(value)


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = (0, 0)
    if not sep or min(size) < 16 or size[0] % 2 or size[1] % 2:
        raise argparse.ArgumentTypeError(f"need WxH with even numbers >= 16, e.g. 2064x2208; got {text!r}")
    return size


def configure(parser: argparse.ArgumentParser) -> None:
    from predictor.traces.options import add_trace_format_arguments

    parser.add_argument(
        "trace",
        type=Path,
        help="recorded trace: HoloLens raw CSV, an EyeNavGS (Meta Quest Pro) raw file, or the project's trace format",
    )
    add_trace_format_arguments(parser)  # --format, --scene-settings (docs/traces.md)
    parser.add_argument("--url", default="http://127.0.0.1:8080", help="server URL (default %(default)s)")
    parser.add_argument(
        "--token", default=None, help="access token (default: the VVCAST_TOKEN environment variable, if set)"
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="seconds of trace to replay (default: to the trace's end; a shorter trace stops at its end)",
    )
    parser.add_argument(
        "--loop",
        action="store_true",
        help="with --duration longer than the trace: play it forward, then backward, and again (a soak run; the "
        "head turns back where the recording ends instead of jumping to its start)",
    )
    parser.add_argument(
        "--start",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="start this many seconds into the trace (default 0)",
    )
    parser.add_argument(
        "--predictor",
        default=None,
        metavar="NAME",
        help="predictor to ask the server for (default: the server's default)",
    )
    parser.add_argument("--codec", choices=CODECS, default=CODECS[0], help=f"video codec (default {CODECS[0]})")
    parser.add_argument(
        "--lat-ms",
        type=non_negative_float,
        default=None,
        metavar="MS",
        help="fix the look-ahead at MS instead of the measured M2P",
    )
    parser.add_argument("--width", type=positive_int, default=640, help="frame width px (640)")
    parser.add_argument("--height", type=positive_int, default=480, help="frame height px (480)")
    parser.add_argument(
        "--warmup",
        type=non_negative_float,
        default=1.0,
        metavar="S",
        help="leave frames shown in the first S seconds out of the summary (default 1)",
    )
    parser.add_argument(
        "--connect-timeout",
        type=positive_float,
        default=20.0,
        metavar="S",
        help="seconds to wait for the WebSocket and WebRTC to connect (default 20)",
    )
    parser.add_argument(
        "--json",
        type=Path,
        default=None,
        metavar="OUT",
        help="write per-frame records and the summary as JSON to OUT",
    )
    parser.add_argument(
        "--report",
        type=Path,
        default=None,
        metavar="PAGE.html",
        help="write an HTML report of the run (summary table, plots over time; headset.report)",
    )
    parser.add_argument(
        "--origin",
        type=number(float),
        nargs=3,
        default=None,
        metavar=("X", "Y", "Z"),
        help=f"where the trace's tracking origin sits in the content, Unity frame, m (default 0 {EYE_HEIGHT_M} 0: a "
        "HoloLens trace starts at the head, so this puts it at standing eye height in front of the demo figure)",
    )
    parser.add_argument(
        "--reconnect",
        action="store_true",
        help="when the session is lost (server restart, network), open a new one with jittered exponential "
        "backoff and go on with the trace (default: end the replay)",
    )
    parser.add_argument(
        "--relay-only",
        action="store_true",
        help="connect the video only through the TURN relay that the server hands out in welcome "
        "(ICE transport policy 'relay'): checks that the relay works",
    )
    parser.add_argument(
        "--poses-over",
        choices=("datachannel", "websocket"),
        default="datachannel",
        help="send the poses on an unordered data channel without retransmissions once it is open (default: a lost "
        "packet costs one pose), or on the WebSocket only (TCP: a lost packet holds the poses after it)",
    )
    parser.add_argument(
        "--views",
        type=int,
        choices=(1, 2),
        default=1,
        help="1: one mono frame of --width x --height; 2: two eyes side by side, each --eye-size (default 1)",
    )
    parser.add_argument(
        "--eye-size",
        type=_size,
        default=None,
        metavar="WxH",
        help="each eye's size in pixels at full resolution, e.g. 2064x2208 (sets --width/--height; with --views 2 "
        "the frame is twice as wide)",
    )
    parser.add_argument(
        "--fps", type=positive_float, default=None, help="frame rate to ask for (default: the server's)"
    )
    parser.add_argument(
        "--scale",
        type=_scale,
        default=1.0,
        metavar="S",
        help="resolution scale to ask for, 0.1..1 (hello.scale: the stream's frame is the size asked for times S; "
        "with adapt the ceiling the server may step up to, with --no-adapt the size it streams at; default 1)",
    )
    parser.add_argument(
        "--prefer",
        choices=("framerate", "resolution"),
        default="framerate",
        help="when the server cannot keep up, what it keeps (hello.prefer): framerate (default: the resolution gives "
        "way) or resolution (the frame rate gives way, down to 0.55 of the rate asked for: half is what a "
        "headset's own reprojection covers)",
    )
    parser.add_argument(
        "--no-adapt",
        action="store_true",
        help="ask the server not to adapt resolution, frame rate or bitrate (default: it adapts)",
    )
    parser.add_argument(
        "--foveation",
        choices=("auto", "on", "off"),
        default="auto",
        help="ask for foveated encoding (docs/foveation.md): auto (default) = on with --views 2, as a headset's "
        "client does, off with one view",
    )
    parser.add_argument(
        "--reprojection",
        choices=("none", "rotation", "depth"),
        default="rotation",
        help="the client's reprojection the seen-picture score rebuilds the shown picture with (default rotation, "
        "as the web client); depth asks the server for each frame's depth grid (docs/replay.md)",
    )
    parser.add_argument(
        "--content-viewport",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="ask for only the content's box of each eye instead of whole eyes (default: whole eyes, as the web "
        "client without ?viewport=1; docs/protocol.md)",
    )
    parser.add_argument(
        "--late-drop-ms",
        type=non_negative_float,
        default=150.0,
        metavar="MS",
        help="drop (do not show) a frame that arrives more than MS after the time it was rendered for (its "
        "frame.target_t_ms: pose time + look-ahead; default 150; 0: show all)",
    )
    parser.add_argument(
        "--no-audio",
        action="store_true",
        help="ask for no sound (hello.audio false): the server sends no audio track and summary.audio is absent",
    )
    parser.add_argument(
        "--score",
        action="store_true",
        help="score the picture the viewer sees (docs/replay.md, 'Seen-picture score'): keep sampled shown frames "
        "beside --json (RUN.score/) during the run, score them against renders at the true pose after it",
    )
    parser.add_argument(
        "--score-every",
        type=positive_int,
        default=None,
        metavar="N",
        help="with --score: sample one display period in N (default: one every 1.5 s of the display rate)",
    )
    parser.add_argument(
        "--display-hz",
        type=positive_float,
        default=None,
        metavar="HZ",
        help="with --score: the headset display's refresh rate, at which the shown picture is sampled and "
        "reprojected (default: the frame rate asked for; a stream asked at 36 fps for a 72 Hz display holds each "
        "frame two refreshes)",
    )
    parser.add_argument(
        "--asset",
        type=Path,
        default=None,
        metavar="PATH",
        help="with --score: the content the server shows, for the references (default: the default asset, as a "
        "vvcast serve without --asset shows)",
    )
    parser.add_argument(
        "--cacert",
        type=Path,
        default=None,
        metavar="FILE",
        help="also trust this PEM certificate for an https:// or wss:// --url (the Docker server's self-signed "
        "certificate; SSL_CERT_FILE replaces the trusted set instead)",
    )
    add_quiet(parser, "no live status line and no text summary")


def _check_before_connecting(args: argparse.Namespace) -> None:
    """Everything the replay will need, checked before it connects: the URL, the outputs' paths (a run is not lost
    at its end for an output that cannot be written; missing folders are made, under a writable one), --score's
    needs. UsageError (exit 2) otherwise."""
    from headset import ws_url

    try:
        ws_url(args.url)
    except ValueError as exc:
        raise UsageError(f"--url: {exc}") from None
    if args.score and args.json is None:
        raise UsageError("--score needs --json OUT (its scoring data goes beside it, OUT.score/)")
    for option, path in (("--json", args.json), ("--report", args.report)):
        if path is not None:
            check_output_file(path, option, create_parents=True)
    if args.score:
        from headset.score.capture import score_folder

        check_output_dir(score_folder(args.json), "--score's folder")


def _config(args: argparse.Namespace, score: Any) -> Any:
    from headset import ReplayConfig

    return ReplayConfig(
        url=args.url,
        token=args.token if args.token is not None else os.environ.get("VVCAST_TOKEN") or None,
        duration_s=args.duration,
        start_s=args.start,
        predictor=args.predictor,
        codec=args.codec,
        lat_ms=args.lat_ms,
        width=args.eye_size[0] if args.eye_size else args.width,
        height=args.eye_size[1] if args.eye_size else args.height,
        views=args.views,
        fps=args.fps,
        scale=args.scale,
        adapt=not args.no_adapt,
        prefer=args.prefer,
        foveation=args.foveation == "on" or (args.foveation == "auto" and args.views == 2),
        content_viewport=args.content_viewport,
        depth=args.reprojection == "depth",
        audio=not args.no_audio,
        late_drop_ms=args.late_drop_ms or None,
        warmup_s=args.warmup,
        connect_timeout_s=args.connect_timeout,
        reconnect=args.reconnect,
        relay_only=args.relay_only,
        pose_channel=args.poses_over == "datachannel",
        score=score,
        ssl_context=client_ssl_context(args.cacert),
        **({"origin_m": tuple(args.origin)} if args.origin is not None else {}),
    )


def run(args: argparse.Namespace) -> int:
    # Imported here so that `vvcast replay --help` stays fast.
    from headset import ReplayError, ReplaySession, format_summary
    from headset.status import run_interactive
    from predictor.traces.options import load_trace_from_args
    from predictor.traces.sampling import interpolate
    from predictor.traces.types import TraceFormatError

    _check_before_connecting(args)
    score = _score_setup(args) if args.score else None
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        trace = load_trace_from_args(args.trace, args)
    except TraceFormatError as exc:
        raise UsageError(f"bad trace: {exc}") from None
    except OSError as exc:
        raise UsageError(f"cannot read trace {args.trace}: {exc.strerror or exc}") from None
    if args.loop:
        from predictor.traces.ping_pong import ping_pong

        if args.duration is None:
            raise UsageError("--loop needs --duration (how long to go back and forth)")
        try:
            trace = ping_pong(trace, args.start + args.duration)
        except ValueError as exc:
            raise UsageError(f"{args.trace}: --loop: {exc}") from None
    config = _config(args, score)
    try:
        session = ReplaySession(trace, config, lambda t_s: interpolate(trace, t_s))
    except ValueError as exc:
        raise UsageError(f"{args.trace}: {exc}") from None
    try:
        result = asyncio.run(run_interactive(session, on_terminal(args.quiet), args.duration))
    except ReplayError as exc:
        hint = "; trust its certificate with --cacert FILE" if "CERTIFICATE_VERIFY_FAILED" in str(exc) else ""
        print_error(PROG, f"{exc}{hint}")
        return exc.exit_code
    data = result.as_json()
    interrupted = str(result.summary.get("aborted") or "").startswith("interrupted")
    if args.json is not None:  # a partial run too (Ctrl-C, a lost session): summary.partial says so
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
        except OSError as exc:
            print_error(PROG, f"--json {args.json}: cannot write it: {exc.strerror or exc}")
            return 1
    if score and not interrupted:  # after the run, so that the live numbers are not disturbed
        data = _score(args.json, data, args.quiet)
        if data is None:
            return 1
    if args.report is not None:  # the run's HTML report (headset/report/page.py)
        from headset.report.cli import write_replay_report

        if not write_replay_report(data, args.report, args.json):
            return 1
    if not args.quiet:
        print(format_summary(result.summary))
        if "seen" in data["summary"]:
            from headset.score.rescore import format_seen

            print(format_seen(data["summary"]["seen"]))
    if result.summary.get("partial") and args.json is not None:
        print(f"{PROG}: partial results (ended early: {result.summary['aborted']}) in {args.json}", file=sys.stderr)
    if interrupted:
        return 130
    return 1 if result.summary.get("aborted") else 0


def _score_setup(args: argparse.Namespace) -> Any:
    """``--score``'s setup (headset.score.wiring.ScoreSetup); UsageError when the content for the references cannot
    be read."""
    from headset.score.capture import score_folder
    from headset.score.reference import AssetIdentity
    from headset.score.wiring import ScoreSetup
    from server.asset import AssetError
    from server.asset.default import default_asset_path

    try:
        asset = args.asset if args.asset is not None else default_asset_path()
        AssetIdentity.of(asset)
    except (AssetError, OSError) as exc:
        raise UsageError(f"--score: cannot read the content for the references: {exc}") from None
    return ScoreSetup(
        folder=score_folder(args.json),
        every=args.score_every,
        asset_path=asset,
        reprojection=args.reprojection,
        display_hz=args.display_hz,
    )


def _score(json_path: Path, data: dict[str, Any], quiet: bool) -> dict[str, Any] | None:
    """Score the run just written (headset.score.rescore), printing the time taken; None after one line on stderr."""
    import time

    from headset.score.rescore import rescore
    from headset.score.runfile import ScoreInputError

    t0 = time.perf_counter()
    try:
        out = rescore(json_path, run=data)
    except (ScoreInputError, OSError) as exc:
        print_error(PROG, f"--score: {exc}")
        return None
    seen = out["summary"]["seen"]
    if not quiet:
        print(f"vvcast replay: scored {seen['frames_scored']} samples in {time.perf_counter() - t0:.1f} s")
    return out
