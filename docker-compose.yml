# flatnav over Zenoh, one container per service, all joined through the router:
#   docker compose build && docker compose up   # flies the `paper` mission
#   docker compose down                         # SIGTERM to all; the recorder finishes its file
# The recording is /data/flight.mcap in the flight-data volume. One image, built once from
# ./Dockerfile by the router service, is shared by every service (pull_policy: never on the
# others, so a same-named image is never pulled from a registry).

services:
  router:
    build: .
    image: flatnav:latest
    pull_policy: build
    command: ["python", "-m", "services.router"]
    environment:
      # 0.0.0.0 here is the router container's own interface on the compose network;
      # no port is published on the host
      ZENOH_LISTEN: tcp/0.0.0.0:7447
    healthcheck:
      # a client exits (code 4) if no router answers: the others start once it listens
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1)"]
      interval: 1s
      timeout: 2s
      retries: 30
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s

  sim:
    image: flatnav:latest
    pull_policy: never
    # lockstep (default): the sim advances on the control command, as fast as the services go;
    # --mode realtime: it steps every control period of wall time instead
    command: ["python", "-m", "services.sim", "--scenario", "paper", "--mode", "lockstep"]
    environment:
      ZENOH_CONNECT: tcp/router:7447
      FLATNAV_PREFIX: flatnav
    depends_on:
      router:
        condition: service_healthy
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s

  vision:
    image: flatnav:latest
    pull_policy: never
    command: ["python", "-m", "services.vision", "--scenario", "paper"]
    environment:
      ZENOH_CONNECT: tcp/router:7447
      FLATNAV_PREFIX: flatnav
    depends_on:
      router:
        condition: service_healthy
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s

  planner:
    image: flatnav:latest
    pull_policy: never
    command: ["python", "-m", "services.planner", "--scenario", "paper"]
    environment:
      ZENOH_CONNECT: tcp/router:7447
      FLATNAV_PREFIX: flatnav
    depends_on:
      router:
        condition: service_healthy
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s

  control:
    image: flatnav:latest
    pull_policy: never
    command: ["python", "-m", "services.control", "--scenario", "paper"]
    environment:
      ZENOH_CONNECT: tcp/router:7447
      FLATNAV_PREFIX: flatnav
    depends_on:
      router:
        condition: service_healthy
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s

  recorder:
    image: flatnav:latest
    pull_policy: never
    command: ["python", "-m", "services.recorder", "--scenario", "paper", "--out", "/data/flight.mcap"]
    environment:
      ZENOH_CONNECT: tcp/router:7447
      FLATNAV_PREFIX: flatnav
    volumes:
      - flight-data:/data
    depends_on:
      router:
        condition: service_healthy
    init: true
    # on SIGTERM it drains what has arrived and finishes the MCAP file (at most ~5 s)
    stop_signal: SIGTERM
    stop_grace_period: 15s

volumes:
  flight-data:
