"""``python -m controller_service NAME --run-id ID --connect ENDPOINT [--credentials -|FILE]
[--parameters JSON] [--rig JSON] [--scheduling pin,fifo,gc] [--slot controller|swap] [--from-seq N]``: one
controller process against a run (``hil run`` starts it and writes the run's credentials to its stdin; ``hil
controller`` is an alias).

The controller side (zenoh, numpy, the controllers) is imported by :func:`run`, not here, so
that ``hil``'s parser, which takes these arguments, stays light, and a Ctrl-C that comes while
it loads is one line (:func:`main`)."""

from __future__ import annotations

import argparse
import signal
import sys


def parser(prog: str = "python -m controller_service") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="run one controller process against a run")
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help="registered controller name or module:Class")
    p.add_argument("--run-id", required=True)
    p.add_argument("--connect", required=True, help="the bridge's zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--credentials", default="-", metavar="-|FILE",
                   help='the run\'s link credentials as JSON {"user": ..., "password": ...}: "-" reads them '
                        "from stdin (default, as hil run passes them), else a file of mode 0600")
    p.add_argument("--parameters", default="{}", help="controller parameters as JSON")
    p.add_argument("--rig", default="", help="rig description as JSON: period [s], io settings and the channel "
                                             "names (controller_service.controllers.base.Rig.to_json)")
    p.add_argument("--scheduling", default="", metavar="pin,fifo,gc",
                   help="what this process gets (controller_service.realtime): pin (to core 1), fifo "
                        "(SCHED_FIFO where permitted), gc (frozen, off in the loop); default none")
    p.add_argument("--slot", default="controller", choices=("controller", "swap"),
                   help="swap: start beside the running controller, to take over from it (hil swap); "
                        "its credentials are the swap slot's")
    p.add_argument("--from-seq", type=int, default=0, metavar="N",
                   help="answer the sensors of tick N and after (a scheduled swap's shadow starts there)")


def run(args: argparse.Namespace) -> int:
    import json

    from controller_service import realtime
    from controller_service.controllers.base import Rig
    from controller_service.node import serve
    from controller_service.protocol.access import load_credentials
    from controller_service.protocol.session import TransportConfigError

    try:
        credentials = load_credentials(args.credentials)
    except TransportConfigError as exc:
        print(f"controller {args.name}: {exc}", file=sys.stderr)
        return 2
    rig = json.loads(args.rig) if args.rig else {}
    options = [o for o in args.scheduling.split(",") if o]
    unknown = sorted(set(options) - set(realtime.OPTIONS))
    if unknown:
        print(f"controller {args.name}: unknown --scheduling {', '.join(unknown)}: known {', '.join(realtime.OPTIONS)}",
              file=sys.stderr)
        return 2
    return serve(args.name, args.run_id, args.connect, credentials, json.loads(args.parameters), Rig.from_json(rig),
                 scheduling=realtime.Scheduling.of(options, realtime.CONTROLLER_CPU), slot=args.slot,
                 from_seq=args.from_seq)


def main(argv=None) -> int:
    """The process: a Ctrl-C at any moment, from the imports on, is one line on stderr (exit
    130), as once it serves (:func:`controller_service.node.serve`)."""
    who = "controller"
    try:
        args = parser().parse_args(argv)
        who = f"controller {args.name}"
        return run(args)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second one while the line goes out changes nothing
        print(f"{who}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
