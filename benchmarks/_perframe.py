"""Benchmark helper: run ``gyroservice`` with the driver fed ONE FRAME PER CALL.

This is the project's per-frame path (the lexer's ``python_scan`` walk, one decode,
one stationarity update and one publisher update per frame; ``replay`` also offers the
publisher a poll after every frame), the reference the batch path is compared against in
``benchmarks/perf_daemon.py``. Benchmark only: it patches :meth:`Pipeline.feed_bytes` in this
process, nothing in the package.

Usage: ``python -m benchmarks._perframe FRAME_BYTES run --config FILE``
       ``python -m benchmarks._perframe FRAME_BYTES replay LOG --config FILE ...``
"""

from __future__ import annotations

import sys

from gyroservice.engine.pipeline import Pipeline


def patch(frame: int) -> None:
    from gyroservice.daemon import commands

    # replay: read and parse the log one frame at a time (one pipeline call + publisher poll offer each)
    commands.replay.__kwdefaults__["chunk"] = frame
    # daemon: every chunk read is fed to the driver one frame at a time
    orig = Pipeline.feed_bytes

    def feed_bytes(self, data: bytes) -> int:
        n = 0
        for k in range(0, len(data), frame):
            n += orig(self, data[k : k + frame])
        return n

    Pipeline.feed_bytes = feed_bytes


if __name__ == "__main__":
    patch(int(sys.argv[1]))
    from gyroservice.cli import main

    sys.exit(main(sys.argv[2:]))
