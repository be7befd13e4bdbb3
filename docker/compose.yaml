# commnav-swarm across containers: a router, the world, the channel proxy, the base station, the recorder and a
# robot service that scales (robots claim their ids from the world):
#
#   docker compose -f docker/compose.yaml up --build --scale robot=4
#
# Every setting is an environment variable with a default below (COMMNAV_ROBOTS must equal the robot scale). The
# nodes wait for the router (start order does not matter), use explicit endpoints (no multicast scouting across
# Docker networks) and report health through `commnav health`. The recording lands in the named volume `runs`
# (/data/run.mcap in the recorder container). tests/integration/test_deploy.py runs exactly these services, with
# this command and environment, in Linux network namespaces.

x-node: &node
  image: commnav-swarm:${COMMNAV_TAG:-latest}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment: &node-env
    COMMNAV_CONNECT: tcp/router:7447
    COMMNAV_SCENARIO: /etc/commnav/scenario.toml
    COMMNAV_ROBOTS: ${COMMNAV_ROBOTS:-4}
    COMMNAV_SWARM: ${COMMNAV_SWARM:-default}
    COMMNAV_CLOCK: ${COMMNAV_CLOCK:-lockstep}
    COMMNAV_JOIN_TIMEOUT: ${COMMNAV_JOIN_TIMEOUT:-120}
    COMMNAV_HEALTH_FILE: /tmp/commnav.health
  volumes:
    - ${COMMNAV_SCENARIO_FILE:-./scenario.toml}:/etc/commnav/scenario.toml:ro
  read_only: true
  tmpfs:
    - /tmp
  cap_drop:
    - ALL
  security_opt:
    - no-new-privileges:true
  healthcheck:
    test: ["CMD", "commnav", "health"]
    interval: 5s
    timeout: 10s
    retries: 3
    start_period: 30s
  depends_on:
    router:
      condition: service_healthy
  restart: "no"

services:
  router:
    image: commnav-swarm:${COMMNAV_TAG:-latest}
    build:
      context: ..
      dockerfile: docker/Dockerfile
    # The official eclipse/zenoh:1.10.2 image (zenohd, matching eclipse-zenoh 1.10.2) works here too:
    #   image: eclipse/zenoh:1.10.2
    #   command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      COMMNAV_HEALTH_FILE: /tmp/commnav.health
    ports:
      - "${COMMNAV_ROUTER_PORT:-7447}:7447/tcp"
    read_only: true
    tmpfs:
      - /tmp
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    healthcheck:
      test: ["CMD", "commnav", "health"]
      interval: 5s
      timeout: 10s
      retries: 3
      start_period: 10s
    restart: "no"

  world:
    <<: *node
    command: ["node", "world", "--require", "recorder"]

  channel:
    <<: *node
    command: ["node", "channel"]

  base:
    <<: *node
    command: ["node", "base"]

  recorder:
    <<: *node
    command: ["node", "recorder"]
    environment:
      <<: *node-env
      COMMNAV_RECORD: /data/run.mcap
    volumes:
      - ${COMMNAV_SCENARIO_FILE:-./scenario.toml}:/etc/commnav/scenario.toml:ro
      - runs:/data

  robot:
    <<: *node
    command: ["node", "robot"]

volumes:
  runs: {}
