"""A sensor's scan as the BEARING_REPORT messages it sends (the emulator's MAVLink edge)."""

from __future__ import annotations

from typing import Any

import numpy as np

from gcs.frames import paper_to_compass
from gcs.link import encode_bearing_scan
from gcs.types import BearingScan

MIN_REPORTED_STD_RAD = 1e-4  # an exact (noise 0) sensor still reports a positive std


def scan_reports(mav: Any, time_usec: int, scan_seq: int, scan: BearingScan) -> list[Any]:
    """BEARING_REPORTs of one scan: paper azimuths become compass bearings (NED, clockwise from
    north), and a std below :data:`MIN_REPORTED_STD_RAD` is raised to it (the link refuses 0)."""
    return list(
        encode_bearing_scan(
            mav,
            time_usec,
            scan_seq,
            np.asarray(paper_to_compass(scan.azimuth_rad), float),
            scan.elevation_rad,
            np.maximum(scan.sigma_az_rad, MIN_REPORTED_STD_RAD),
            np.maximum(scan.sigma_el_rad, MIN_REPORTED_STD_RAD),
        )
    )
