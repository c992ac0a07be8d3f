# Add to compose.yaml on the machine that runs the router, so that simulators on other
# machines can connect to it (deploy/README.md §Several machines):
#
#   docker compose -f compose.yaml -f deploy/compose.multihost.yaml up -d
#
# The port is open to every machine that can reach this one: on an untrusted network,
# use TLS and user/password authentication (deploy/README.md §Security).
services:
  router:
    ports:
      - "${HDDPG_ROUTER_PORT:-7447}:7447"
