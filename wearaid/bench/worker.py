"""The timing process of ``wearaid bench``: ``python -m wearaid.bench.worker FRAMES CONFIG BENCH``.

FRAMES is the ``.npz`` of :func:`wearaid.bench.speed.render_frames`; CONFIG and BENCH are the
JSON of the effective ``Config`` and ``SpeedBenchConfig``. Prints the per-frame timings as JSON
on stdout, progress on stderr. A process of its own, so that its peak memory is the
pipeline's.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from wearaid.config import Config
from wearaid.errors import WearaidError
from wearaid.schema import build


def main(argv: Sequence[str] | None = None) -> int:
    """Time the frames; return the exit status."""
    from wearaid.bench.speed import load_bench_json, time_frames

    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 3:
        print(
            "usage: python -m wearaid.bench.worker FRAMES.npz CONFIG.json BENCH.json",
            file=sys.stderr,
        )
        return 2
    frames, config_json, bench_json = (Path(a) for a in args)

    def progress(message: str) -> None:
        print(f"bench worker: {message}", file=sys.stderr, flush=True)

    try:
        config = build(Config, json.loads(config_json.read_text()), "")
        bench = load_bench_json(bench_json.read_text())
        report = time_frames(frames, config, bench, progress)
    except WearaidError as exc:
        print(f"bench worker: error: {exc}", file=sys.stderr)
        return 1
    json.dump(report, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
