# Generated from services/dataflow.yml by `python -m services.manifest compose`;
# tests/test_deploy_files.py checks that it is up to date. Do not edit by hand.
#   docker compose build && docker compose up   # flies the `paper` mission
#   docker compose --profile hardware up radio   # the radio to the real card
#   docker compose down   # SIGTERM to all; the recorder finishes its file
# One image, built once by the router service, shared by every service
# (pull_policy: never on the others: nothing is pulled from a registry). The
# router listens on 0.0.0.0 inside its container, on the compose network only.
# Access control (services/access.py): make the secrets first, fresh, with
#   python -m services.access secrets --dictionary /run/secrets/flatnav-users
services:
  router:
    build: .
    image: flatnav:latest
    pull_policy: build
    command: [python, -m, services.router]
    environment: {ZENOH_CONFIG: /run/secrets/flatnav-router}
    healthcheck:
      test: [CMD, python, -c, 'import socket; socket.create_connection((''127.0.0.1'', 7447), 1)']
      interval: 1s
      timeout: 2s
      retries: 30
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-router, flatnav-users]
  sim:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.sim, --scenario, paper, --mode, lockstep, --thrust-from, control/command]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: sim, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-sim}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-sim]
  vision:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.vision, --scenario, paper]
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
    command: [python, -m, services.planner, --scenario, paper]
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
    command: [python, -m, services.control, --scenario, paper]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: control, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-control}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    secrets: [flatnav-control]
  radio:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.radio, --scenario, paper, --profile, hardware, --port, /dev/rfcomm0]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: radio, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-radio}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    profiles: [hardware]
    devices: ['/dev/rfcomm0:/dev/rfcomm0']
    secrets: [flatnav-radio]
  recorder:
    image: flatnav:latest
    pull_policy: never
    command: [python, -m, services.recorder, --scenario, paper, --out, /data/flight.mcap]
    environment: {ZENOH_CONNECT: 'tcp/router:7447', FLATNAV_PREFIX: flatnav, ZENOH_USER: recorder, ZENOH_PASSWORD_FILE: /run/secrets/flatnav-recorder}
    depends_on:
      router: {condition: service_healthy}
    init: true
    stop_signal: SIGTERM
    stop_grace_period: 15s
    volumes: ['flight-data:/data']
    secrets: [flatnav-recorder]
volumes: {flight-data: null}
secrets:
  flatnav-router: {file: ./secrets/router.json5}
  flatnav-users: {file: ./secrets/users.txt}
  flatnav-sim: {file: ./secrets/sim.password}
  flatnav-vision: {file: ./secrets/vision.password}
  flatnav-planner: {file: ./secrets/planner.password}
  flatnav-control: {file: ./secrets/control.password}
  flatnav-radio: {file: ./secrets/radio.password}
  flatnav-recorder: {file: ./secrets/recorder.password}
