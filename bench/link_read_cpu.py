"""Benchmark: the read path's CPU per frame on a recorded flight, new against old in one process.

Every vehicle frame of a recorded ``flight.tlog`` (``standoff-gcs run`` / ``demo``) is first
decoded both ways and compared field for field (``gcs.link.fast_decode.decode_v2`` against the
codec's ``decode``: the same class, attributes, values, header), then timed, each frame once
per repeat and the **minimum over the repeats per frame** kept (the machine's load filtered
out), mean per message type:

* ``codec``: the codec's ``decode`` (pymavlink's generated decoder, what the link used for
  every frame before issue 16's fast paths, and still the reference);
* ``fast``: :func:`gcs.link.fast_decode.decode_v2`;
* ``feed``: :meth:`gcs.link.Link.feed` of the frame as one datagram (decode, route, counters:
  the whole read path after ``recvfrom``), and ``feed_parse_char`` the same with
  ``fast_datagrams`` off (pymavlink's byte parser, the oldest path).

    python bench/link_read_cpu.py RUN/flight.tlog [--repeats 7]
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if not os.environ.get("PYTHONPATH"):
    sys.path.insert(0, str(ROOT))

from gcs.link import open_link  # noqa: E402
from gcs.link.fast_decode import decode_v2  # noqa: E402
from gcs.link.signing import SigningMAVLink  # noqa: E402
from gcs.tools.replay import tlog_records  # noqa: E402


def same(a: object, b: object) -> bool:
    va, vb = dict(vars(a)), dict(vars(b))
    ha, hb = va.pop("_header"), vb.pop("_header")
    return type(a) is type(b) and vars(ha) == vars(hb) and list(va) == list(vb) and va == vb


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("tlog")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--gcs-sysid", type=int, default=255)
    args = ap.parse_args()
    frames = [
        (m.get_type(), bytes(m.get_msgbuf()))
        for _, m in tlog_records(args.tlog)
        if m.get_srcSystem() != args.gcs_sysid
    ]
    codec = SigningMAVLink(None, srcSystem=255, srcComponent=190)
    fast = SigningMAVLink(None, srcSystem=255, srcComponent=190)
    bad = sum(
        not same(decode_v2(fast, bytearray(f)), codec.decode(bytearray(f))) for _, f in frames
    )
    print(f"{len(frames)} vehicle frames; fast decode != codec decode: {bad}")
    links = []
    for fast_datagrams in (True, False):
        link = open_link("udpin:127.0.0.1:0", 255, 190)
        link.fast_datagrams = fast_datagrams
        links.append(link)
    addr = ("127.0.0.1", 5555)
    pc = time.perf_counter
    n = len(frames)
    cols = ("codec", "fast", "feed", "feed_parse_char")
    best = np.full((len(cols), n), np.inf)
    gc.collect()
    gc.disable()
    try:
        for _ in range(args.repeats):
            for j, (_t, f) in enumerate(frames):
                b = bytearray(f)
                t0 = pc()
                codec.decode(b)
                t1 = pc()
                decode_v2(fast, b)
                t2 = pc()
                links[0].feed(f, addr)
                t3 = pc()
                links[1].feed(f, addr)
                t4 = pc()
                for i, dt in enumerate((t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                    if dt < best[i, j]:
                        best[i, j] = dt
    finally:
        gc.enable()
        for link in links:
            link.close()
    types = np.array([t for t, _ in frames])
    print(f"us a frame, min over {args.repeats} repeats per frame, mean per type:")
    print(f"{'':>20} " + " ".join(f"{c:>15}" for c in cols))
    for k in [*sorted(set(types)), "ALL"]:
        sel = np.ones(n, bool) if k == "ALL" else types == k
        row = " ".join(f"{best[i, sel].mean() * 1e6:15.2f}" for i in range(len(cols)))
        print(f"{k:>20} {row}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
