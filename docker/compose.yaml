# The whole stack on one compose network: a Zenoh router, the ground-station daemon, the
# emulated fleet talking MAVLink to the daemon, and a terminal `watch` of the status feed.
#
#   docker compose -f docker/compose.yaml up --build        # from the repository root
#   docker compose -f docker/compose.yaml run --rm watch    # the live table in your terminal
#
# Ports: MAVLink UDP 14550 (daemon, udpin), Zenoh TCP 7447 (router). Mission files are mounted
# read-only from ../missions, never baked into the image; the daemon's logs go to volume gcs-data.
#
# A large Monte Carlo grid on a Dask cluster of this image (profile "grid": not started by a
# plain `up`); the result and its resumable journal land in volume grid-data:
#
#   docker compose -f docker/compose.yaml --profile grid up --build --scale worker=8 evaluate
#
# The evaluate service's command is the grid; override it with `run evaluate standoff-gcs ...`.
name: standoff

x-standoff: &standoff
  image: standoff:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  init: true
  volumes:
    - ../missions:/missions:ro

services:
  zenoh-router:
    image: eclipse/zenoh:${ZENOH_TAG:-latest}
    init: true
    command: ["-c", "/zenoh/router.json5"]
    volumes:
      - ./zenoh/router.json5:/zenoh/router.json5:ro
    ports:
      - "7447:7447/tcp"        # lets a host-side `standoff-gcs watch` connect too

  gcs:
    <<: *standoff
    command:
      - standoff-gcs
      - run
      - --mission
      - /missions/paper-4uav.yaml
      - --mavlink
      - udpin:0.0.0.0:14550
      - --out
      - /data
      - --zenoh-config
      - /config/gcs-zenoh.json5
    volumes:
      - ../missions:/missions:ro
      - ./zenoh/gcs.json5:/config/gcs-zenoh.json5:ro
      - gcs-data:/data
    ports:
      - "14550:14550/udp"      # a real vehicle or SITL on the host can talk to the daemon
    depends_on:
      - zenoh-router

  sim:
    <<: *standoff
    command:
      - standoff-sim
      - --mission
      - /missions/paper-4uav.yaml
      - --gcs
      - udpout:gcs:14550
      - --speedup
      - "1"
    depends_on:
      - gcs

  watch:
    <<: *standoff
    command: ["standoff-gcs", "watch", "--connect", "tcp/zenoh-router:7447"]
    tty: true
    stdin_open: true
    depends_on:
      - zenoh-router

  scheduler:
    <<: *standoff
    profiles: ["grid"]
    command: ["dask", "scheduler", "--port", "8786", "--no-dashboard"]

  worker:
    <<: *standoff
    profiles: ["grid"]
    # one single-threaded worker per container: the runs are numpy-bound and hold the GIL
    command: ["dask", "worker", "tcp://scheduler:8786", "--nthreads", "1", "--no-dashboard"]
    depends_on:
      - scheduler

  evaluate:
    <<: *standoff
    profiles: ["grid"]
    command:
      - standoff-gcs
      - evaluate
      - --mission
      - /missions/paper-4uav.yaml
      - --runs
      - "50"
      - --noise-deg
      - 0,0.5,1,2
      - --alpha
      - 1,0.9,0.8
      - --seed
      - "1"
      - --scheduler
      - tcp://scheduler:8786
      - --json
      - /data/eval.json
      - --resume
      - --quiet
    volumes:
      - ../missions:/missions:ro
      - grid-data:/data
    depends_on:
      - worker

volumes:
  gcs-data:
  grid-data:
