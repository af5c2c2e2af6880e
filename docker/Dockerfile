# syntax=docker/dockerfile:1
# One image for the ground station (standoff-gcs) and the emulated fleet (standoff-sim).
# Build from the repository root:   docker build -f docker/Dockerfile -t standoff .
# Run:   docker run --rm -v "$PWD/missions:/missions:ro" standoff standoff-gcs check /missions/paper-4uav.yaml
# No mission is baked in: mount mission files at /missions. See docker/README.md.

# ---- builder: the project's wheel plus wheels of all its dependencies -------------------------
FROM python:3.11-slim AS builder
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python -m pip install build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY gcs ./gcs
COPY sim_vehicles ./sim_vehicles
RUN python -m build --wheel --outdir /wheels . \
 && python -m pip wheel --wheel-dir /wheels /wheels/standoff-*.whl

# ---- runtime: the wheel installed, nothing else of the source tree ----------------------------
FROM python:3.11-slim AS runtime
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 \
    PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 MPLBACKEND=Agg
RUN --mount=type=bind,from=builder,source=/wheels,target=/wheels \
    python -m pip install --no-index --find-links /wheels /wheels/standoff-*.whl
RUN useradd --create-home --uid 10001 --user-group --shell /usr/sbin/nologin standoff \
 && mkdir -p /data /missions /config \
 && chown standoff:standoff /data
USER standoff
WORKDIR /data
# MAVLink from the vehicles (udpin on the daemon side). Zenoh (tcp 7447) is the router's port;
# the daemon and `watch` connect out to it as clients, so this image listens on nothing else.
EXPOSE 14550/udp
VOLUME ["/data"]
# No ENTRYPOINT: the command picks the program, e.g. `standoff-gcs run ...` or `standoff-sim ...`.
CMD ["standoff-gcs", "--help"]
