"""The Stone Soup peer: a conventional tracker fed the very bearing scans our pipeline saw.

What a user who would not use this product would build with Stone Soup (optional extra
``peers``): one track per known target, a nearly-constant-velocity motion model, an extended
Kalman filter with Stone Soup's bearing-elevation measurement model placed at each sensor
(``CartesianToElevationBearing`` with ``translation_offset`` = the sensor position) and
global-nearest-neighbour association (``GNNWith2DAssignment`` over a Mahalanobis
``DistanceHypothesiser``), run sensor by sensor at each step (the same sequential order as our
association). Each track starts at the time and place of our ANLSE's first estimate of its
target, so both start from the same information.

It has NO re-initiation step: a track that loses its target (a long occlusion, a turn outside
its gate) coasts for ever, whereas ours re-acquires (:mod:`gcs.pipeline.reacquire`). Its ARMSE
is therefore comparable with ours only on runs where it lost no target; ``bench`` prints the
lost-target count of both beside the errors (:data:`REINITIATION`).

Frame: our local ENU metres; state (x, vx, y, vy, z, vz). Stone Soup's bearing is atan2(y, x)
counter-clockwise from +x and its elevation asin(z / r): the paper's angles, unchanged.
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.types import StepInput

FloatArray = NDArray[np.float64]

_EPOCH = _dt.datetime(2000, 1, 1)

REINITIATION = "none (a lost track coasts; compare errors only where no target was lost)"


def available() -> bool:
    """True when Stone Soup is installed (``pip install -e '.[peers]'``)."""
    try:
        import stonesoup  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class PeerResult:
    estimate_m: FloatArray  # (K, N, 3) track position after step k's scans (NaN: no track yet)
    step_ms: FloatArray  # (K,) wall time per step (predict, associate, update; all sensors)


def run_stonesoup(
    inputs: Sequence[StepInput],
    first_estimate_m: FloatArray,
    first_step: NDArray[np.int64],
    *,
    accel_noise_mps2: float = 2.0,
    initial_sigma_m: float = 150.0,
    initial_speed_sigma_mps: float = 20.0,
    gate_mahalanobis: float = 10.0,
) -> PeerResult:
    """Track the N targets through ``inputs`` (one StepInput per step, the recorded scans).

    ``first_estimate_m`` (N, 3) and ``first_step`` (N,) give each target's first ANLSE estimate
    and the step it came at (-1: never); the track starts there with zero velocity,
    ``initial_sigma_m`` position and ``initial_speed_sigma_mps`` velocity 1-sigma.
    Defaults were tuned by hand on paper-4uav (q 0.5 m/s^2 or gate 5 lose the tracks in turns;
    q 5 m/s^2 is noisier): white-acceleration 2 m/s^2, Mahalanobis gate 10.
    """
    from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
    from stonesoup.hypothesiser.distance import DistanceHypothesiser
    from stonesoup.measures import Mahalanobis
    from stonesoup.models.measurement.nonlinear import CartesianToElevationBearing
    from stonesoup.models.transition.linear import (
        CombinedLinearGaussianTransitionModel,
        ConstantVelocity,
    )
    from stonesoup.predictor.kalman import ExtendedKalmanPredictor
    from stonesoup.types.angle import Bearing, Elevation
    from stonesoup.types.array import CovarianceMatrix, StateVector
    from stonesoup.types.detection import Detection
    from stonesoup.types.state import GaussianState
    from stonesoup.types.track import Track
    from stonesoup.updater.kalman import ExtendedKalmanUpdater

    q = accel_noise_mps2**2
    transition = CombinedLinearGaussianTransitionModel(
        [ConstantVelocity(q), ConstantVelocity(q), ConstantVelocity(q * 1e-4)]
    )
    predictor = ExtendedKalmanPredictor(transition)
    updater = ExtendedKalmanUpdater(measurement_model=None)  # each detection brings its model
    hypothesiser = DistanceHypothesiser(
        predictor, updater, measure=Mahalanobis(), missed_distance=gate_mahalanobis
    )
    associator = GNNWith2DAssignment(hypothesiser)

    n_tgt = first_estimate_m.shape[0]
    k_steps = len(inputs)
    est = np.full((k_steps, n_tgt, 3), np.nan)
    step_ms = np.zeros(k_steps)
    tracks: dict[int, Track] = {}
    p0 = np.diag([initial_sigma_m**2, initial_speed_sigma_mps**2] * 2 + [initial_sigma_m**2, 1.0])
    models: dict[tuple[int, float, float, float, float, float], CartesianToElevationBearing] = {}
    for k, inp in enumerate(inputs):
        stamp = _EPOCH + _dt.timedelta(seconds=float(inp.time_s))
        t0 = time.perf_counter()
        for first in np.nonzero(first_step == k)[0]:
            x, y, z = first_estimate_m[first]
            sv = StateVector([x, 0.0, y, 0.0, z, 0.0])
            tracks[int(first)] = Track([GaussianState(sv, CovarianceMatrix(p0), stamp)])
        if tracks:
            live = set(tracks.values())
            for scan in inp.scans:
                if len(scan.azimuth_rad) == 0:
                    continue
                sp = np.asarray(scan.sensor_position_m, float)
                dets = set()
                for az, el, sa, se in zip(
                    scan.azimuth_rad,
                    scan.elevation_rad,
                    scan.sigma_az_rad,
                    scan.sigma_el_rad,
                    strict=True,
                ):
                    key = (scan.uav_index, float(sp[0]), float(sp[1]), float(sp[2]), sa, se)
                    model = models.get(key)
                    if model is None:
                        model = CartesianToElevationBearing(
                            ndim_state=6,
                            mapping=(0, 2, 4),
                            noise_covar=CovarianceMatrix(np.diag([se**2, sa**2])),
                            translation_offset=StateVector(sp),
                        )
                        models[key] = model
                    dets.add(
                        Detection(
                            StateVector([Elevation(el), Bearing(az)]),
                            timestamp=stamp,
                            measurement_model=model,
                        )
                    )
                hyps = associator.associate(live, dets, stamp)
                for track, hyp in hyps.items():
                    if hyp:
                        track.append(updater.update(hyp))
            for n, track in tracks.items():
                state = track.state
                if state.timestamp != stamp:  # no detection this step: predict to now
                    state = predictor.predict(state, timestamp=stamp)
                est[k, n] = np.asarray(state.state_vector, float).ravel()[[0, 2, 4]]
        step_ms[k] = (time.perf_counter() - t0) * 1e3
        models.clear()
    return PeerResult(est, step_ms)
