# Generated from services/dataflow.yml by `python -m services.compose`;
# tests/test_deploy_files.py checks that it is up to date. Do not edit by hand.
#   docker compose up --exit-code-from mission   # builds the image the first
#       time, flies the `paper` mission, prints progress and the summary, ends
#       with the mission's exit code
#   docker compose --profile hardware up --exit-code-from mission   # + the radio
#   docker compose --profile live up --exit-code-from mission   # + the Foxglove
#       live view on ws://127.0.0.1:8765
#   docker compose run --rm replay [--service NAME]   # replay the recording
#   docker compose --profile replay up play   # play it onto the bus, on its
#       timing, in Foxglove on ws://127.0.0.1:8765 (docs/services.md, play)
#   docker compose --profile campaign up --scale worker=4 --exit-code-from sweep
#       sweep   # flatnav sweep on a Dask scheduler and 4 workers (docs/campaigns.md)
#   docker compose down -v   # remove the containers, the recording and the
#       credentials (fresh ones on the next up)
# One image, built once by the router service, shared by every service
# (pull_policy: never on the others: nothing is pulled from a registry). The
# router listens on 0.0.0.0 inside its container, on the compose network only.
# docs/deploy.md: several hosts, routers per site, TLS.
# Access control (services/access.py): the router makes a password per service
# on the first up, in a volume per service; each service mounts its own
# (services/compose_secrets.py).
services:
  router:
    build: .
    image: flatnav:latest
    pull_policy: build
    command: [python, -m, services.router, --credentials, /secrets]
    environment: {ZENOH_LISTEN: 'tcp/0.0.0.0:7447'}
    healthcheck:
      test: [CMD, python, -c, 'import socket; socket.create_connection((''127.0.0.1'', 7447), 1)']
      interval: 1s
      timeout: 2s
      retries: 30
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-router:/secrets/router', 'secrets-sim:/secrets/sim', 'secrets-vision:/secrets/vision',
      'secrets-planner:/secrets/planner', 'secrets-control:/secrets/control', 'secrets-estimator:/secrets/estimator',
      'secrets-radio:/secrets/radio', 'secrets-card:/secrets/card', 'secrets-camera:/secrets/camera',
      'secrets-foxglove:/secrets/foxglove', 'secrets-memory:/secrets/memory', 'secrets-recorder:/secrets/recorder',
      'secrets-launcher:/secrets/launcher', 'secrets-watch:/secrets/watch', 'secrets-play:/secrets/play']
  mission:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, flatnav_app.cli, watch, --scenario, paper]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: watch, ZENOH_PASSWORD_FILE: /secrets/watch/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-watch:/secrets/watch:ro']
  sim:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, sim, --scenario, paper, --mode, lockstep, --thrust-from, control/command]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: sim, ZENOH_PASSWORD_FILE: /secrets/sim/password}
    depends_on:
      router: {condition: service_healthy}
      mission: {condition: service_started}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-sim:/secrets/sim:ro']
  vision:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, vision, --scenario, paper, --image, sim/camera]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: vision, ZENOH_PASSWORD_FILE: /secrets/vision/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-vision:/secrets/vision:ro']
  planner:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, planner, --scenario, paper, --state, sim/state]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: planner, ZENOH_PASSWORD_FILE: /secrets/planner/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-planner:/secrets/planner:ro']
  control:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, control, --scenario, paper, --state, '']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: control, ZENOH_PASSWORD_FILE: /secrets/control/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-control:/secrets/control:ro']
  estimator:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, estimator, --scenario, paper, --mode, lockstep, --thrust-from,
      control/command, --clock, sim, --link, 'False']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: estimator, ZENOH_PASSWORD_FILE: /secrets/estimator/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-estimator:/secrets/estimator:ro']
  radio:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, radio, --scenario, paper, --profile, hardware, --port, /dev/rfcomm0]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: radio, ZENOH_PASSWORD_FILE: /secrets/radio/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [hardware]
    devices: ['/dev/rfcomm0:/dev/rfcomm0']
    volumes: ['secrets-radio:/secrets/radio:ro']
  camera:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.camera, --scenario, paper, --profile, hardware, --source, '0']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: camera, ZENOH_PASSWORD_FILE: /secrets/camera/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [hardware]
    devices: ['/dev/video0:/dev/video0']
    volumes: ['secrets-camera:/secrets/camera:ro']
  foxglove:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, foxglove, --scenario, paper, --profile, live, --host, 0.0.0.0,
      --port, '8765']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: foxglove, ZENOH_PASSWORD_FILE: /secrets/foxglove/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [live]
    ports: ['127.0.0.1:8765:8765']
    volumes: ['secrets-foxglove:/secrets/foxglove:ro']
  memory:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, memory, --scenario, paper]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: memory, ZENOH_PASSWORD_FILE: /secrets/memory/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['secrets-memory:/secrets/memory:ro']
  recorder:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, recorder, --scenario, paper, --out, /data/flight.mcap, --mode,
      lockstep]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: recorder, ZENOH_PASSWORD_FILE: /secrets/recorder/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['flight-data:/data', 'secrets-recorder:/secrets/recorder:ro']
  replay:
    image: flatnav:latest
    pull_policy: never
    entrypoint: [python, -m, flatnav_app.cli, replay, /data/flight.mcap]
    command: [--service, vision]
    volumes: ['flight-data:/data:ro']
    profiles: [replay]
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  play:
    image: flatnav:latest
    pull_policy: never
    entrypoint: [python, -m, flatnav_app.cli, play, /data/flight.mcap, --prefix, play, --live, '8765',
      --live-host, 0.0.0.0]
    command: [--rate, '1']
    volumes: ['flight-data:/data:ro', 'secrets-play:/secrets/play:ro']
    profiles: [replay]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: play, ZENOH_PASSWORD_FILE: /secrets/play/password}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    ports: ['127.0.0.1:8765:8765']
  scheduler:
    image: flatnav:latest
    pull_policy: never
    profiles: [campaign]
    command: [dask, scheduler, --host, 0.0.0.0, --port, '8786', --no-dashboard]
    healthcheck:
      test: [CMD, python, -c, 'import socket; socket.create_connection((''127.0.0.1'', 8786), 1)']
      interval: 1s
      timeout: 2s
      retries: 60
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  worker:
    image: flatnav:latest
    pull_policy: never
    profiles: [campaign]
    command: [dask, worker, 'tcp://scheduler:8786', --nthreads, '1', --no-dashboard]
    depends_on:
      scheduler: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
  sweep:
    image: flatnav:latest
    pull_policy: never
    profiles: [campaign]
    entrypoint: [python, -m, flatnav_app.cli, sweep, --scheduler, 'tcp://scheduler:8786', --out, /data/sweep,
      --quiet]
    command: [--scenario, paper, --runs, '20']
    volumes: ['campaign-data:/data']
    depends_on:
      scheduler: {condition: service_healthy}
      worker: {condition: service_started}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
volumes: {flight-data: null, campaign-data: null, secrets-router: null, secrets-sim: null, secrets-vision: null,
  secrets-planner: null, secrets-control: null, secrets-estimator: null, secrets-radio: null, secrets-card: null,
  secrets-camera: null, secrets-foxglove: null, secrets-memory: null, secrets-recorder: null, secrets-launcher: null,
  secrets-watch: null, secrets-play: null}
