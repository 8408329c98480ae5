"""python -m services.recorder: one participant's session, every message of the rig, into MCAP.

Records every message under sc/<rig>/ (JSON, with JSON Schemas from the msgspec types), the
liveliness changes and the holograms as foxglove.SceneUpdate, into OUT/participant-ID.mcap (a
restart writes participant-ID.2.mcap, ... and never touches the earlier file), flushed at every
trial boundary and every --flush-s seconds, so a SIGKILL loses at most the last interval.
Prints "recorder: recording PATH" once it is recording. Tables from recordings:
python -m services.recorder.tables RECORDING... --trials trials.csv. Example:

  python -m services.recorder --out data --participant P07 --rig study1 --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from common.runtime import service_main
from common.session import SessionOptions

NAME = "recorder"
log = logging.getLogger(f"sc.{NAME}")


def add_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("recorder")
    g.add_argument("--out", metavar="DIR", required=True, help="folder of the recordings (made if missing)")
    g.add_argument(
        "--participant",
        metavar="ID",
        required=True,
        help="participant id (letters, digits, '_', '-'): the file is DIR/participant-ID.mcap",
    )
    g.add_argument(
        "--flush-s",
        type=float,
        default=1.0,
        metavar="S",
        help="longest time between flushes (chunk closed and fsynced), s; trial boundaries flush at once (default 1)",
    )
    g.add_argument(
        "--compression", choices=("zstd", "lz4", "none"), default="zstd", help="chunk compression (default zstd)"
    )


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    from common.service import Node
    from services.recorder.node import RecorderNode
    from services.recorder.recording import Recorder
    from services.recorder.segments import check_participant, create_segment

    check_participant(args.participant)
    if not 0.0 < args.flush_s <= 3600.0:
        raise ValueError(f"flush-s: {args.flush_s} is outside (0, 3600]")
    with Node(NAME, opts) as node:
        try:
            path, segment, stream = create_segment(args.out, args.participant)
        except OSError as exc:
            raise ValueError(f"out: cannot create a recording in {args.out!r} ({exc.strerror or exc})") from exc
        recorder = Recorder(stream, opts.rig, args.participant, segment, compression=args.compression)
        recorder.flush()  # the header and the recording's metadata are on disk before anything else
        rec_node = RecorderNode(node, recorder, args.flush_s)
        print(f"recorder: recording {path}", flush=True)
        log.info("recording participant %s, segment %d, into %s", args.participant, segment, path)
        rec_node.run(stop)


if __name__ == "__main__":
    sys.exit(service_main(NAME, __doc__.split("\n\n")[0], add_args, run))
