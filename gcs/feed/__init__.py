"""The operator status feed: the daemon's picture published over Eclipse Zenoh.

* :mod:`gcs.feed.schema`: the JSON payloads (pure functions, the public contract) and
  :class:`~gcs.feed.schema.VehicleInfo`;
* :mod:`gcs.feed.publisher`: :class:`~gcs.feed.publisher.StatusFeed`, the Zenoh edge (imports
  ``zenoh``; imported lazily here so that ``import gcs.feed`` stays cheap);
* :mod:`gcs.feed.watch`: ``standoff-gcs watch``, the operators' terminal view.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gcs.feed.schema import SCHEMA_VERSION, StepSnapshot, Topics, VehicleInfo, health_from_counters

if TYPE_CHECKING:
    from gcs.feed.publisher import FeedError, StatusFeed, feed_config


def __getattr__(name: str) -> Any:
    if name in ("StatusFeed", "FeedError", "feed_config", "DEFAULT_LISTEN"):
        from gcs.feed import publisher

        return getattr(publisher, name)
    raise AttributeError(f"module 'gcs.feed' has no attribute {name!r}")


__all__ = [
    "SCHEMA_VERSION",
    "FeedError",
    "StatusFeed",
    "StepSnapshot",
    "Topics",
    "VehicleInfo",
    "feed_config",
    "health_from_counters",
]
