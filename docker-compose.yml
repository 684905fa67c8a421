# Generated from services/dataflow.yml by `python -m services.manifest compose`;
# tests/test_deploy_files.py checks that it is up to date. Do not edit by hand.
#   docker compose build && docker compose up   # flies the `paper` mission
#   docker compose --profile hardware up radio   # the radio to the real card
#   docker compose down   # SIGTERM to all; the recorder finishes its file
# One image, built once by the router service, shared by every service
# (pull_policy: never on the others: nothing is pulled from a registry). The
# router listens on 0.0.0.0 inside its container, on the compose network only.
services:
  router:
    build: .
    image: flatnav:latest
    pull_policy: build
    command: [python, -m, services.router]
    environment: {ZENOH_LISTEN: 'tcp/0.0.0.0:7447'}
    healthcheck:
      test: [CMD, python, -c, 'import socket; socket.create_connection((''127.0.0.1'', 7447), 1)']
      interval: 1s
      timeout: 2s
      retries: 30
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  sim:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.sim, --scenario, paper, --mode, lockstep, --thrust-from, control/command]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  vision:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.vision, --scenario, paper, --image, sim/camera]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  planner:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.planner, --scenario, paper]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  control:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.control, --scenario, paper, --state, '']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  estimator:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.estimator, --scenario, paper, --mode, lockstep, --thrust-from, control/command]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  radio:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.radio, --scenario, paper, --profile, hardware, --port, /dev/rfcomm0]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [hardware]
    devices: ['/dev/rfcomm0:/dev/rfcomm0']
  camera:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.camera, --scenario, paper, --profile, hardware, --source, '0']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [hardware]
    devices: ['/dev/video0:/dev/video0']
  recorder:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.recorder, --scenario, paper, --out, /data/flight.mcap]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['flight-data:/data']
volumes: {flight-data: null}
