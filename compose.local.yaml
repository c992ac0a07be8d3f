# Override for a machine with no image registry and host networking only (this
# project's CI/dev machine; deploy/README.md §"On this machine"):
#
#   ../shared/tools/docker-local up                 # dockerd + base image hddpg-base:bookworm
#   ../shared/tools/docker-local wheels wheelhouse torch==2.13.0 <deps> 'setuptools>=68' wheel
#   docker-compose -f compose.yaml -f compose.local.yaml up --build --scale sim=2
#
# - every service: network_mode host (all traffic stays on loopback), built offline from
#   the local base image and ./wheelhouse;
# - the router: our own image running `hddpg router` on tcp/127.0.0.1:7447 with the same
#   config file, in place of the unpullable eclipse/zenoh image (zenohd);
# - pid host: under host networking every replica has the host's name and would have
#   pid 1, so the simulator id <hostname>-<pid> would repeat; host pids are distinct.

x-local-build: &local-build
  context: .
  network: host
  args:
    BASE_IMAGE: hddpg-base:bookworm
    WHEELHOUSE: wheelhouse

x-local-env: &local-env
  HDDPG_ZENOH_CONNECT: tcp/127.0.0.1:7447

services:
  router:
    image: ${HDDPG_IMAGE:-hddpg:latest}
    build: *local-build
    network_mode: host
    command:
      - hddpg
      - router
      - --zenoh-config
      - /etc/zenoh/router.json5
      - --zenoh-listen
      - tcp/127.0.0.1:7447
    environment:
      <<: *local-env
    healthcheck:
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "router"]
      interval: 5s
      timeout: 5s
      retries: 5
      start_period: 10s

  learner:
    build: *local-build
    network_mode: host
    environment:
      <<: *local-env

  sim:
    build: *local-build
    network_mode: host
    pid: host
    environment:
      <<: *local-env

  evaluator:
    build: *local-build
    network_mode: host
    environment:
      <<: *local-env
