# Generated from services/dataflow.yml by `python -m services.compose`;
# tests/test_deploy_files.py checks that it is up to date. Do not edit by hand.
#   docker compose build
#   docker compose up --exit-code-from mission   # flies the `paper` mission,
#       prints progress and the summary, ends with the mission's exit code
#   docker compose --profile hardware up --exit-code-from mission   # + the radio
#   docker compose --profile live up --exit-code-from mission   # + the Foxglove
#       live view on ws://127.0.0.1:8765
#   docker compose run --rm replay [--service NAME]   # replay the recording
#   docker compose --profile replay up play   # play it onto the bus, on its
#       timing, in Foxglove on ws://127.0.0.1:8765 (docs/services.md, play)
#   docker compose --profile campaign up --scale worker=4 --exit-code-from sweep
#       sweep   # flatnav sweep on a Dask scheduler and 4 workers (docs/campaigns.md)
#   docker compose down -v   # remove the containers and the recording's volume
# One image, built once by the router service, shared by every service
# (pull_policy: never on the others: nothing is pulled from a registry). The
# router listens on 0.0.0.0 inside its container, on the compose network only.
# docs/deploy.md: several hosts, routers per site, TLS.
# Access control (services/access.py): make the secrets first, fresh, with
#   python -m services.access secrets --readable --dictionary /run/secrets/flatnav-users
#   (or FLATNAV_SECRETS=DIR for another folder of them)
services:
  router:
    build: .
    image: flatnav:latest
    pull_policy: build
    command: [python, -m, services.router]
    environment: {ZENOH_CONFIG: /run/secrets/flatnav-router.json5}
    healthcheck:
      test: [CMD, python, -c, 'import socket; socket.create_connection((''127.0.0.1'', 7447), 1)']
      interval: 1s
      timeout: 2s
      retries: 30
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-router.json5, flatnav-users]
  mission:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, flatnav_app.cli, watch, --scenario, paper]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: watch, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-watch}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-watch]
  sim:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, sim, --scenario, paper, --mode, lockstep, --thrust-from, control/command]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: sim, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-sim}
    depends_on:
      router: {condition: service_healthy}
      mission: {condition: service_started}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-sim]
  vision:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, vision, --scenario, paper, --image, sim/camera]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: vision, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-vision}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-vision]
  planner:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, planner, --scenario, paper, --state, sim/state]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: planner, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-planner}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-planner]
  control:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, control, --scenario, paper, --state, '']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: control, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-control}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-control]
  estimator:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, estimator, --scenario, paper, --mode, lockstep, --thrust-from,
      control/command, --clock, sim, --link, 'False']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: estimator, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-estimator}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-estimator]
  radio:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, radio, --scenario, paper, --profile, hardware, --port, /dev/rfcomm0]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: radio, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-radio}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [hardware]
    devices: ['/dev/rfcomm0:/dev/rfcomm0']
    secrets: [flatnav-radio]
  camera:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.camera, --scenario, paper, --profile, hardware, --source, '0']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: camera, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-camera}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [hardware]
    devices: ['/dev/video0:/dev/video0']
    secrets: [flatnav-camera]
  foxglove:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, foxglove, --scenario, paper, --profile, live, --host, 0.0.0.0,
      --port, '8765']
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: foxglove, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-foxglove}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [live]
    ports: ['127.0.0.1:8765:8765']
    secrets: [flatnav-foxglove]
  memory:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, memory, --scenario, paper]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: memory, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-memory}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-memory]
  recorder:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.node, recorder, --scenario, paper, --out, /data/flight.mcap, --mode,
      lockstep]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: recorder, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-recorder}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['flight-data:/data']
    secrets: [flatnav-recorder]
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
    volumes: ['flight-data:/data:ro']
    profiles: [replay]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: play, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-play}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    ports: ['127.0.0.1:8765:8765']
    secrets: [flatnav-play]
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
volumes: {flight-data: null, campaign-data: null}
secrets:
  flatnav-router.json5: {file: '${FLATNAV_SECRETS:-./secrets}/router.json5'}
  flatnav-users: {file: '${FLATNAV_SECRETS:-./secrets}/users.txt'}
  flatnav-watch: {file: '${FLATNAV_SECRETS:-./secrets}/watch.password'}
  flatnav-sim: {file: '${FLATNAV_SECRETS:-./secrets}/sim.password'}
  flatnav-vision: {file: '${FLATNAV_SECRETS:-./secrets}/vision.password'}
  flatnav-planner: {file: '${FLATNAV_SECRETS:-./secrets}/planner.password'}
  flatnav-control: {file: '${FLATNAV_SECRETS:-./secrets}/control.password'}
  flatnav-estimator: {file: '${FLATNAV_SECRETS:-./secrets}/estimator.password'}
  flatnav-radio: {file: '${FLATNAV_SECRETS:-./secrets}/radio.password'}
  flatnav-camera: {file: '${FLATNAV_SECRETS:-./secrets}/camera.password'}
  flatnav-foxglove: {file: '${FLATNAV_SECRETS:-./secrets}/foxglove.password'}
  flatnav-memory: {file: '${FLATNAV_SECRETS:-./secrets}/memory.password'}
  flatnav-recorder: {file: '${FLATNAV_SECRETS:-./secrets}/recorder.password'}
  flatnav-play: {file: '${FLATNAV_SECRETS:-./secrets}/play.password'}
