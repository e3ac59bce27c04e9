"""``vvcast score RUN.json``: rescore a run saved by ``vvcast replay --score --json RUN.json`` without a server
(another reprojection method, FLIP left out, another output), docs/replay.md "Seen-picture score".

Exit codes: 0 scored; 2 bad arguments, a missing run, a run without scoring data, a truncated frames file, a run of
other content than the asset, or an output that cannot be written (one line on stderr; nothing half-written).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from server.cli_common import UsageError, add_quiet, check_output_file, non_negative_int


def configure(parser: argparse.ArgumentParser) -> None:
    from headset.score.runfile import METHODS

    parser.add_argument("run", type=Path, metavar="RUN.json", help="a run written by vvcast replay --score --json")
    parser.add_argument(
        "--reprojection",
        choices=METHODS,
        default=None,
        help="rebuild the shown picture with this client reprojection method (default: the run's own)",
    )
    parser.add_argument(
        "--out", type=Path, default=None, metavar="OUT.json", help="write the scored run here (default: RUN.json)"
    )
    parser.add_argument(
        "--asset",
        type=Path,
        default=None,
        metavar="PATH",
        help="the content the run showed, to draw the references (default: the path the run recorded; it must be "
        "the same content)",
    )
    parser.add_argument("--no-flip", action="store_true", help="leave out FLIP (the costly metric)")
    parser.add_argument(
        "--workers", type=non_negative_int, default=0, metavar="N", help="scoring processes (default: min(2, cores))"
    )
    add_quiet(parser, "no summary of the scores")


def run(args: argparse.Namespace) -> int:
    import time

    from headset.score.rescore import format_seen, rescore
    from headset.score.runfile import ScoreInputError
    from headset.score.scoring import ScoreOptions

    check_output_file(args.out or args.run, "--out" if args.out else "RUN.json", create_parents=True)
    options = ScoreOptions(reprojection=args.reprojection, flip=not args.no_flip, workers=args.workers)
    t0 = time.perf_counter()
    try:
        out = rescore(args.run, args.out, args.asset, options)
    except ScoreInputError as exc:
        raise UsageError(exc) from None
    except OSError as exc:
        raise UsageError(f"cannot write {args.out or args.run}: {exc.strerror or exc}") from None
    if args.quiet:
        return 0
    print(format_seen(out["summary"]["seen"]))
    print(f"vvcast score: {args.run} -> {args.out or args.run} in {time.perf_counter() - t0:.1f} s")
    return 0
