"""``flowplan view``: the web viewer, served on this machine or written as one HTML file."""

from __future__ import annotations

import errno

from flowplan.cli.plan import planner_from_args
from flowplan.core.errors import FlowplanError
from flowplan.data.scenarionet import WindowConfig
from flowplan.viz.web.collect import collect
from flowplan.viz.web.page import write_static
from flowplan.viz.web.server import ViewerServer


def run_view(args) -> int:
    if args.samples < 1:
        raise FlowplanError("--samples must be >= 1")
    if args.limit is not None and args.limit < 1:
        raise FlowplanError("--limit must be >= 1")
    planner = planner_from_args(args) if (args.method or args.checkpoint) else None
    entries = collect(args.paths, plans=args.plans or (), planner=planner, samples=args.samples, seed=args.seed,
                      skip_bad=args.skip_bad, limit=args.limit, window=WindowConfig(stride=args.window_stride))
    kinds = {k: sum(e.summary["kind"] == k for e in entries) for k in ("scene", "rollout")}
    what = ", ".join(f"{n} {k}{'s' if n != 1 else ''}" for k, n in kinds.items() if n)
    if args.static:
        out = write_static(entries, args.static)
        print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB: {what}); open it in a browser, no server needed")
        return 0
    try:
        server = ViewerServer(entries, args.host, args.port, quiet=not args.log_requests)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise FlowplanError(f"port {args.port} on {args.host} is in use; --port 0 picks a free one") from None
        raise FlowplanError(f"cannot serve on {args.host}:{args.port}: {e.strerror or e}") from None
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"note: serving on {args.host}, reachable from other machines")
    print(f"flowplan viewer at {server.url} ({what}); Ctrl-C stops it", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped")
    finally:
        server.server_close()
    return 0
