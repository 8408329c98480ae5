# The full rig in containers: `docker compose up --build` (or docker-compose, v1.29+).
#
#   router      zenohd (eclipse/zenoh, the version of the eclipse-zenoh Python package); every
#               service connects to it. docker-compose.embedded-router.yml swaps in the
#               project's own router (python -m services.router) from the project's image.
#   robot_sim, inference, arbiter, input (the simulated operator), viz_bridge, recorder:
#               one container each, from the project's image (Dockerfile); healthy once its
#               liveliness token sc/<rig>/alive/<service> is up (python -m common.health).
#   study       the study runner: participant SC_PARTICIPANT's protocol on the live rig,
#               surveys answered by the simulated participant's model; it exits when done
#               (run it again, or restart it, to resume after a crash).
#
# Overrides: docker-compose.override.yml is read with this file when no -f is given; it
# publishes the router's port and the viewers' on SC_PUBLISH_HOST [127.0.0.1; 0.0.0.0 for
# other machines and a headset]. With -f, name every file (or set COMPOSE_FILE):
#   docker-compose.override.yml         the published ports (bridge network: the default)
#   docker-compose.host.yml             host networking, everything on 127.0.0.1, instead of
#                                       the override (engines with no bridge network:
#                                       dockerd --bridge=none)
#   docker-compose.embedded-router.yml  the project's router instead of the eclipse/zenoh image
#   docker-compose.gamepad.yml          input from a real PlayStation pad (/dev/input passed through)
#   docker-compose.session.yml          a real participant's session, paced from the experimenter's
#                                       console (what `python -m rig session` runs)
#
# Settings (environment or .env; defaults in brackets): SC_RIG [demo], SC_ROUTER_PORT [7447],
# SC_FOXGLOVE_PORT [8765], SC_HTTPS_PORT [8443], SC_LOCKSTEP [0; 1 = deterministic, as fast as
# the pipeline allows, simulated operator only], SC_SEED [0: the simulated operator's],
# SC_PARTICIPANT [1: the study runner's participant and the recorder's PNN], SC_STUDY_SEED [0],
# SC_OBJECTS [A,B,C,D], SC_SURVEY [model; terminal = a person answers: docker compose run --rm
# study], SC_MODE [peer], SC_IMAGE [shared-control-rig:latest], SC_BASE_IMAGE
# [python:3.11-slim], and extra flags per service: SC_ROBOT_SIM_ARGS, SC_INFERENCE_ARGS,
# SC_ARBITER_ARGS, SC_INPUT_ARGS, SC_VIZ_ARGS, SC_RECORDER_ARGS, SC_STUDY_ARGS (e.g.
# SC_INFERENCE_ARGS="--beta 600"). Data (recordings, study progress, the viz bridge's CA and
# registration) is in the volume rig-data.

x-project: &project
  image: ${SC_IMAGE:-shared-control-rig:latest}
  build:
    context: .
    args:
      BASE_IMAGE: ${SC_BASE_IMAGE:-python:3.11-slim}
  restart: unless-stopped
  stop_grace_period: 5s
  depends_on:
    router:
      condition: service_started

x-env: &env
  SC_RIG: ${SC_RIG:-demo}
  SC_MODE: ${SC_MODE:-peer}
  SC_CONNECT: tcp/router:${SC_ROUTER_PORT:-7447}

x-health: &health
  interval: 10s
  timeout: 8s
  retries: 3
  start_period: 60s

services:
  router:
    image: eclipse/zenoh:1.10.2
    entrypoint: ["/zenohd", "--no-multicast-scouting", "--rest-http-port", "none"]
    command: ["--listen", "tcp/0.0.0.0:${SC_ROUTER_PORT:-7447}"]
    restart: unless-stopped
    stop_grace_period: 5s

  robot_sim:
    <<: *project
    command: ["sc-service", "robot_sim"]
    environment:
      <<: *env
      SC_LOCKSTEP: ${SC_LOCKSTEP:-0}
      SC_ARGS: ${SC_ROBOT_SIM_ARGS:-}
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "common.health", "--quiet", "robot_sim"]

  inference:
    <<: *project
    command: ["sc-service", "inference"]
    environment:
      <<: *env
      SC_ARGS: ${SC_INFERENCE_ARGS:-}
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "common.health", "--quiet", "inference"]

  arbiter:
    <<: *project
    command: ["sc-service", "arbiter"]
    environment:
      <<: *env
      SC_LOCKSTEP: ${SC_LOCKSTEP:-0}
      SC_ARGS: ${SC_ARBITER_ARGS:-}
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "common.health", "--quiet", "arbiter"]

  input:
    <<: *project
    command: ["sc-service", "input", "--source", "simulated", "--seed", "${SC_SEED:-0}"]
    environment:
      <<: *env
      SC_LOCKSTEP: ${SC_LOCKSTEP:-0}
      SC_ARGS: ${SC_INPUT_ARGS:-}
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "common.health", "--quiet", "input"]

  viz_bridge:
    <<: *project
    command: ["sc-service", "viz_bridge", "--host", "0.0.0.0", "--state-dir", "/data/viz",
              "--foxglove-port", "${SC_FOXGLOVE_PORT:-8765}", "--https-port", "${SC_HTTPS_PORT:-8443}"]
    environment:
      <<: *env
      SC_LOCKSTEP: ${SC_LOCKSTEP:-0}
      SC_ARGS: ${SC_VIZ_ARGS:-}
    volumes: ["rig-data:/data"]
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "common.health", "--quiet", "viz_bridge"]

  recorder:
    <<: *project
    command: ["sc-service", "recorder", "--out", "/data/recordings"]
    environment:
      <<: *env
      SC_PARTICIPANT: ${SC_PARTICIPANT:-1}  # records participant PNN
      SC_ARGS: ${SC_RECORDER_ARGS:-}
    volumes: ["rig-data:/data"]
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "common.health", "--quiet", "recorder"]

  study:
    <<: *project
    command: ["sc-service", "study", "--participant", "${SC_PARTICIPANT:-1}", "--study-seed", "${SC_STUDY_SEED:-0}",
              "--objects", "${SC_OBJECTS:-A,B,C,D}", "--survey", "${SC_SURVEY:-model}", "--out", "/data/study"]
    environment:
      <<: *env
      SC_ARGS: ${SC_STUDY_ARGS:-}
    volumes: ["rig-data:/data"]
    # Exits 0 when the participant is done; a crash or a rig fault exits non-zero, and the
    # restart resumes at the first trial not completed (the progress file is in rig-data).
    restart: on-failure:3
    depends_on:
      router: {condition: service_started}
      robot_sim: {condition: service_healthy}
      inference: {condition: service_healthy}
      arbiter: {condition: service_healthy}
      input: {condition: service_healthy}
      viz_bridge: {condition: service_healthy}
      recorder: {condition: service_healthy}

volumes:
  rig-data:
