# hddpg with Docker Compose: one Zenoh router, the learner, N simulators, the evaluator.
#
#   cp .env.example .env            # pick the experiment, run id, simulator count
#   docker compose up --build       # Ctrl-C (or `docker compose down`) stops the run
#   docker compose up --scale sim=8 # more simulators; any number may join or leave
#
# Every hddpg service is a Zenoh client of the router (HDDPG_ZENOH_MODE/CONNECT below) and
# runs from the image the Dockerfile builds. The run folders (config, logs, checkpoints,
# eval.jsonl, plots) live on the named volume `runs`; bringing the stack up again with the
# same HDDPG_RUN resumes that run from its newest checkpoint. Start order: the router
# is healthy -> the learner starts -> once its liveliness token is up -> sims, evaluator.
# On this machine (no registry, host networking only) add compose.local.yaml; see
# deploy/README.md.

x-hddpg: &hddpg
  image: ${HDDPG_IMAGE:-hddpg:latest}
  build:
    context: .
    args:
      BASE_IMAGE: ${HDDPG_BASE_IMAGE:-python:3.11-slim-bookworm}
      WHEELHOUSE: ${HDDPG_WHEELHOUSE:-}
  environment: &hddpg-env
    HDDPG_RUN: ${HDDPG_RUN:-smoke}
    HDDPG_ZENOH_MODE: client
    HDDPG_ZENOH_CONNECT: ${HDDPG_ZENOH_CONNECT:-tcp/router:7447}
  volumes:
    - runs:/app/runs
  restart: unless-stopped
  stop_grace_period: 20s

services:
  router:
    # the official Zenoh router, the same version as the eclipse-zenoh Python package
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./deploy/zenoh-router.json5:/etc/zenoh/router.json5:ro
    # Not published: on one machine only the compose network reaches it. To let simulators
    # on other machines in, add deploy/compose.multihost.yaml (deploy/README.md).
    environment:
      RUST_LOG: ${HDDPG_ROUTER_LOG:-info}
    healthcheck:
      # the REST plugin (deploy/zenoh-router.json5) answers once zenohd runs
      test: ["CMD-SHELL", "wget -q -O /dev/null 'http://127.0.0.1:8000/@/*/router' || exit 1"]
      interval: 5s
      timeout: 5s
      retries: 5
      start_period: 10s
    restart: unless-stopped

  learner:
    <<: *hddpg
    command:
      - hddpg
      - learner
      - --config
      - ${HDDPG_CONFIG:-configs/smoke.toml}
      - --run
      - ${HDDPG_RUN:-smoke}
      - --runs-dir
      - /app/runs
    healthcheck:
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "learner"]
      interval: 5s
      timeout: 10s
      retries: 3
      start_period: 120s
    depends_on:
      router:
        condition: service_healthy

  sim:
    <<: *hddpg
    # no container_name, no --instance: each replica's simulator id is <hostname>-<pid>,
    # and the hostname is the container's own id, so `--scale sim=N` gives N distinct ids
    command:
      - hddpg
      - sim
      - --config
      - ${HDDPG_CONFIG:-configs/smoke.toml}
      - --run
      - ${HDDPG_RUN:-smoke}
      - --runs-dir
      - /app/runs
    scale: ${HDDPG_SIMS:-2}
    depends_on:
      router:
        condition: service_healthy
      learner:
        condition: service_healthy

  evaluator:
    <<: *hddpg
    command:
      - hddpg
      - evaluator
      - --config
      - ${HDDPG_CONFIG:-configs/smoke.toml}
      - --run
      - ${HDDPG_RUN:-smoke}
      - --runs-dir
      - /app/runs
    depends_on:
      router:
        condition: service_healthy
      learner:
        condition: service_healthy

volumes:
  runs: {}
