"""Make the repository root importable when pytest is run without installing the package, and
keep every daemon the suite starts (in this process or a child) off the operator's Zenoh port
7447: without a config file the feed listens on an OS-chosen port instead."""

import os
import sys
from pathlib import Path

os.environ["STANDOFF_FEED_LISTEN"] = "tcp/127.0.0.1:0"

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
