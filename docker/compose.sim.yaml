# The simulated stack (common/stacks/sim.toml) in containers, one process each, on one
# bridge network: the Zenoh router, the simulator (MAVLink autopilot, Ping360, Ping1D,
# stereo camera) and the onboard services, each `asv run NAME --connect tcp/router:7447`.
# The services reach the simulator's devices by its service name (docker/sim-config/*.toml
# replace the loopback addresses of the bundled stack). Published on the host's loopback
# only: the dashboard http://127.0.0.1:8080 and the router tcp/127.0.0.1:7447 (so
# `asv status` on the host sees the stack).
#
#     docker compose -f docker/compose.sim.yaml up --build
#     docker compose -f docker/compose.sim.yaml exec webui asv run webui --print-token
#     asv status --once 3 --connect tcp/127.0.0.1:7447
#
# The image is docker/atom.Dockerfile's `sim` target: the atom extra plus the simulator
# and perception (the CPU wheel of torch, torch==2.13.0). Each container's health check is
# its own heartbeat on the bus (health/NAME within 5 s).
name: asv-sim

x-asv: &asv
  image: asv-nav-sim:local
  build:
    context: ..
    dockerfile: docker/atom.Dockerfile
    target: sim
  restart: on-failure
  networks: [asv]
  environment: &asv-env
    ASV_VEHICLE: heron
    ASV_VEHICLE_DESCRIPTION: heron-sim
    ASV_ZENOH_CONNECT: tcp/router:7447
    OMP_NUM_THREADS: "1"
  volumes:
    - ./sim-config:/etc/asv/sim-config:ro
  depends_on: [router]

services:
  router:
    <<: *asv
    command: [run, router, --listen, tcp/0.0.0.0:7447]
    depends_on: []
    ports:
      - "127.0.0.1:7447:7447"
    healthcheck:
      test: [CMD, asv, topic, echo, health/router, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 30s
      retries: 3

  sim:
    <<: *asv
    command: [run, sim, --connect, tcp/router:7447, --config, /etc/asv/sim-config/sim.toml]
    healthcheck:
      test: [CMD, asv, topic, echo, health/sim, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  vehicle:
    <<: *asv
    command: [run, vehicle, --connect, tcp/router:7447, --config, /etc/asv/sim-config/vehicle.toml]
    depends_on: [router, sim]
    healthcheck:
      test: [CMD, asv, topic, echo, health/vehicle, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  controller:
    <<: *asv
    command: [run, controller, --connect, tcp/router:7447]
    healthcheck:
      test: [CMD, asv, topic, echo, health/controller, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  perception:
    <<: *asv
    command: [run, perception, --connect, tcp/router:7447]
    healthcheck:
      test: [CMD, asv, topic, echo, health/perception, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  sonar:
    <<: *asv
    command: [run, sonar, --connect, tcp/router:7447, --config, /etc/asv/sim-config/sonar.toml]
    depends_on: [router, sim]
    healthcheck:
      test: [CMD, asv, topic, echo, health/sonar, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  mapper:
    <<: *asv
    command: [run, mapper, --connect, tcp/router:7447]
    healthcheck:
      test: [CMD, asv, topic, echo, health/mapper, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  planner:
    <<: *asv
    command: [run, planner, --connect, tcp/router:7447]
    healthcheck:
      test: [CMD, asv, topic, echo, health/planner, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  executor:
    <<: *asv
    command: [run, executor, --connect, tcp/router:7447]
    volumes:
      - ./sim-config:/etc/asv/sim-config:ro
      - state:/var/lib/asv
    healthcheck:
      test: [CMD, asv, topic, echo, health/executor, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

  webui:
    <<: *asv
    command: [run, webui, --connect, tcp/router:7447, --config, /etc/asv/sim-config/webui.toml]
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - ./sim-config:/etc/asv/sim-config:ro
      - state:/var/lib/asv
    healthcheck:
      test: [CMD, asv, topic, echo, health/webui, --count, "1", --timeout, "5"]
      interval: 30s
      timeout: 20s
      start_period: 60s
      retries: 3

networks:
  asv:
    driver: bridge

volumes:
  state:
