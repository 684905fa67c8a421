# The dataflow manifest: every node of a flight, declared once (services/manifest.py reads it).
# The launcher (`flatnav run`), the in-process run (`--inproc`), replay, the sim's wait
# list, access control, the CLI's choices and docker-compose.yml (services/compose.py) all
# derive from it; no node is known there by its name. A new service is a folder
# services/<name>/ (node.py, args.py) and one entry here; `python -m services.node NAME`
# runs it as its own process (services/node.py).
#
# endpoints: `flatnav run --endpoint NAME`: the profile it flies (below; the default endpoint
#   is the one without), and wall_time: on wall time, never lockstep (a serial link, a real
#   vehicle).
#
# Per node:
#   node       module:Class built as Class(cfg, bus, **args) on any transport (omit for a
#              node that only runs as a process, such as the recorder)
#   driver     module:Class that runs it as a process instead of a plain node (optional):
#              Class(ctx, bus, node_or_none), ctx a services.runtime.ServiceContext
#   module     what `python -m` runs for it as a process (default: services.node NAME);
#              one that does more than services.runtime.main (the camera: its source
#              checked before it joins the bus)
#   inputs     topic keys it subscribes to ("**": every key under the prefix)
#   outputs    topic keys it publishes
#   latched    outputs a newcomer can ask for (a restarted node gets the latest one)
#   checkpoint the latched output a restarted node is rebuilt from (its whole state); the
#              recorder remembers it when the node that published it is the one that died
#   delivery   direct (on zenoh's thread, no hand-off: the lockstep round trip),
#              queued (handled on the service's thread, in arrival order), or
#              batched (woken once per batch: nobody waits for it)
#   restart    how often the launcher restarts it after a crash (0: never)
#   lockstep   member: the sim's barrier waits for its acks (flatnav/lockstep.py);
#              leader: it holds the barrier and starts once every other node is alive
#   in_loop    a member control may fly on: when the scenario has it in the loop, the sim
#              waits for its ack of every frame's target in every phase (services/sim/node.py)
#   replay     flatnav replay can feed it its recorded inputs
#   replay_order  recorded (default): as the recorder received them; time: by message time,
#              ties in the order of `inputs` (for inputs from several publishers, which can
#              reach the recorder out of causal order; services/replay.py says why)
#   stop       order of stopping, low first (the recorder last, so it records the end)
#   args       keyword arguments of the node (strings, numbers, booleans)
#   args_type  module:Struct: its args typed (services/args.py), checked when this file is
#              read and when the service starts
#   clock      the flight's clock (one per endpoint): progress, the small steady topic the
#              launcher follows its time on; wall: true for wall time without a simulator
#              (the node starts last, its first output being t = 0; its clean exit, the
#              mission's end or a signal ends the flight, the actuator put in failsafe first)
#   actuator   drives the vehicle; status: its output saying it sends failsafe frames (at
#              the end of a wall-clock flight the nodes commanding it stop first, then it)
#   records    the arg naming the file it records the flight to (the launcher gives each
#              start the next part in the flight's folder; the first such node's is the
#              flight's recording)
#   run_args   arg -> the `flatnav run` option that sets it, when given (--port, --camera,
#              --live)
#   pty        arg -> end of the pseudo-terminal pair the launcher opens when a node takes
#              each end (device: the slave's path; fd: the master, handed over as fd:N)
#   volumes    docker compose volumes (name:/path), for nodes that write files
#   devices    docker compose devices (host:container), for nodes that drive hardware
#   profiles   endpoints the node flies with (flatnav run --endpoint hil|radio: profiles
#              hil|hardware; --live: live); without: every flight. docker compose offers
#              hardware and live.
#   without    endpoints the node does not fly with (the sim: not with the real Phantom)
#   profile_args  args an endpoint overrides
#   compose_args  args a docker compose container overrides
#   ports      docker compose ports (host:container), published on the host's loopback
#   warm       modules the node needs only later, imported in a background thread once it is
#              alive, so its token does not wait for them (a use before they are in waits
#              for the import; services/runtime.py)
#   priority   real-time scheduling (SCHED_FIFO, 1-99) of its process, for the nodes on the
#              loop's critical path (state -> command -> vehicle): vision, the recorder and
#              the rest never delay a step; without the right (CAP_SYS_NICE) or with
#              FLATNAV_REALTIME_PRIORITY=0 it runs at normal priority (services/runtime.py)

endpoints:
  sim: {}
  hil: {profile: hil, wall_time: true}         # radio -> pseudo-terminal -> card -> sim
  radio: {profile: hardware, wall_time: true}  # the real Phantom

nodes:
  sim:
    node: services.sim.node:SimNode
    driver: services.sim.driver:SimDriver
    inputs: [control/command, card/output, mission/status, lockstep/ack]
    outputs: [sim/state, sim/camera, sim/target_truth, sim/altimeter, sensors/imu,
              sensors/altimeter]
    delivery: direct
    priority: 50
    lockstep: leader
    without: [hardware]   # the real Phantom: no simulator, everything on wall time
    clock: {progress: sim/target_truth}   # 15 Hz, small: not the control-rate traffic
    args: {mode: lockstep, thrust_from: control/command}
    args_type: services.sim.args:SimArgs
    # hardware in the loop: the thrusts are what the card drives, on wall time
    profile_args: {hil: {mode: realtime, thrust_from: card/output}}

  vision:
    node: services.vision.node:VisionNode
    inputs: [sim/altimeter, sim/camera, camera/image]
    outputs: [vision/target, vision/track]
    latched: [vision/track]
    checkpoint: vision/track
    delivery: queued
    priority: 40
    warm: [filterpy.kalman]   # the tracker's filter, at the first detection (0.7 s of imports)
    replay: true
    args: {image: sim/camera}   # the frames' topic: the renderer's, or the camera service's
    args_type: services.vision.args:VisionArgs
    profile_args: {hardware: {image: camera/image}}

  planner:
    node: services.planner.node:PlannerNode
    inputs: [vision/target, sim/state, state/estimate]
    outputs: [planner/plan, mission/status, lockstep/ack, planner/state]
    latched: [planner/plan, mission/status, lockstep/ack, planner/state]
    checkpoint: planner/state
    delivery: direct
    lockstep: member
    replay: true
    replay_order: time
    args: {state: sim/state}   # the vehicle state the mission logic reads
    args_type: services.planner.args:PlannerArgs
    profile_args: {hardware: {state: state/estimate}}

  control:
    node: services.control.node:ControlNode
    inputs: [sim/state, planner/plan, state/estimate]
    outputs: [control/command]
    delivery: direct
    priority: 50
    replay: true
    args: {state: ""}   # "": control.state of the scenario (truth or estimate)
    args_type: services.control.args:ControlArgs
    profile_args: {hardware: {state: estimate}}

  estimator:
    # the state estimate (flatnav/estimator.py); idle unless control depends on it
    node: services.estimator.node:EstimatorNode
    driver: services.estimator.driver:EstimatorDriver
    inputs: [sensors/imu, sensors/altimeter, control/command, card/output, vision/target,
             sim/state, camera/time_base]
    outputs: [state/estimate, lockstep/ack, estimator/state]
    # a restarted sim takes over every member's latest ack; a restarted estimator, the
    # filter's checkpoint
    latched: [lockstep/ack, estimator/state]
    checkpoint: estimator/state
    delivery: direct
    priority: 50
    lockstep: member
    # control may fly on its estimate: then (flatnav.config.estimator_in_loop) the sim
    # waits for its ack of every frame's target in every phase, not only while tracking
    in_loop: true
    replay: true
    replay_order: time
    # clock sim: ticks on sim/state's times; wall: at the control rate of wall time on the
    # camera's time base, found from the first targets' arrivals (no simulator)
    args: {mode: lockstep, thrust_from: control/command, clock: sim, link: false}
    args_type: services.estimator.args:EstimatorArgs
    # hardware in the loop: the thrusts the card drives (the sim's), on wall time
    profile_args: {hil: {mode: realtime, thrust_from: card/output},
                   hardware: {mode: realtime, clock: wall, link: true}}

  radio:
    driver: services.radio.driver:RadioDriver
    inputs: [control/command]
    outputs: [radio/status]
    delivery: queued
    priority: 50
    profiles: [hil, hardware]
    actuator: {status: radio/status}
    args: {port: ""}   # "": radio.port of the scenario
    args_type: services.radio.args:RadioArgs
    run_args: {port: port}
    pty: {port: device}   # hardware in the loop: it writes to the pseudo-terminal's slave
    profile_args: {hardware: {port: /dev/rfcomm0}}
    devices: ["/dev/rfcomm0:/dev/rfcomm0"]

  card:
    # the joystick card's emulator (the reference for the PIC18F2520 firmware)
    driver: services.card.driver:CardDriver
    inputs: [sim/state]
    outputs: [card/output]
    delivery: queued
    priority: 50
    profiles: [hil]
    # clock sim: off until the first sim/state, then on sim time; wall: on the bench
    args: {port: "loop://", clock: sim}
    args_type: services.card.args:CardArgs
    pty: {port: fd}   # the master side, open in its process

  camera:
    # a real video source (device, file, stream) on camera/image, for the real Phantom
    driver: services.camera.driver:CameraDriver
    module: services.camera   # an unopenable source exits 2 before the bus (its __main__.py)
    inputs: []
    outputs: [camera/image, camera/time_base]
    latched: [camera/time_base]   # its t = 0 on its host's clock: the estimator's time base
    delivery: queued
    restart: 0   # its first frame is the flight's t = 0: a restart would start time over
    profiles: [hardware]
    # no simulator: the flight's time is the camera's; the launcher follows the estimate
    clock: {progress: state/estimate, wall: true}
    args: {source: ""}
    args_type: services.camera.args:CameraArgs
    run_args: {source: camera}
    profile_args: {hardware: {source: "0"}}   # the first video device (/dev/video0)
    devices: ["/dev/video0:/dev/video0"]

  foxglove:
    # the live view: the flight on a Foxglove WebSocket (only reads; nobody waits for it)
    driver: services.foxglove.driver:FoxgloveDriver
    inputs: [sim/state, state/estimate, sim/camera, camera/image, vision/target, vision/track,
             planner/plan, mission/status]
    delivery: batched
    profiles: [live]
    args: {host: 127.0.0.1, port: 8765}
    args_type: services.foxglove.args:FoxgloveArgs
    run_args: {port: live, host: live_host}   # flatnav run --live, flatnav play --live-host
    # in a container it listens on the compose network; the host sees it on its loopback
    compose_args: {host: 0.0.0.0}
    ports: ["127.0.0.1:8765:8765"]

  memory:
    driver: services.memory.driver:MemoryDriver
    inputs: ["**"]      # the last payload of every key, answered to queries (services/memory)
    delivery: batched   # remembered on arrival; nobody waits for it
    stop: 1

  recorder:
    driver: services.recorder.driver:RecorderDriver
    inputs: ["**"]
    outputs: [lockstep/ack]   # of each state and target it has (services/recorder/driver.py)
    delivery: batched   # its acks go out on arrival, not from this loop
    lockstep: member   # the sim never steps past a state the recording does not hold
    stop: 1
    records: out
    args: {out: /data/flight.mcap, mode: lockstep}
    args_type: services.recorder.args:RecorderArgs
    volumes: ["flight-data:/data"]
