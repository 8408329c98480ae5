# The project's own router (python -m services.router, from the project's image) instead of the
# eclipse/zenoh image, e.g. where no registry is reachable:
#
#   docker compose -f docker-compose.yml -f docker-compose.override.yml -f docker-compose.embedded-router.yml up
#   docker compose -f docker-compose.yml -f docker-compose.host.yml -f docker-compose.embedded-router.yml up
#
# It declares the rig's liveliness token sc/<rig>/alive/router, which is its health check.
services:
  router:
    image: ${SC_IMAGE:-shared-control-rig:latest}
    build:
      context: .
      args:
        BASE_IMAGE: ${SC_BASE_IMAGE:-python:3.11-slim}
    entrypoint: ["sc-service", "router"]
    environment:
      SC_RIG: ${SC_RIG:-demo}
      SC_ROUTER_PORT: ${SC_ROUTER_PORT:-7447}  # for the health check (the router reads SC_CONNECT: not set)
    healthcheck:
      test: ["CMD-SHELL", "python -m common.health --quiet router --connect tcp/127.0.0.1:$$SC_ROUTER_PORT"]
      interval: 10s
      timeout: 8s
      retries: 3
      start_period: 30s
