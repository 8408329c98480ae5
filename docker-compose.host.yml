# Host networking: every container shares the host's network stack, and the rig stays on
# 127.0.0.1 (router, services' own listeners, viewers). For engines with no bridge network
# (dockerd --bridge=none, as on the development machines) and for single services started on
# the host against the containers' rig (--connect tcp/127.0.0.1:$SC_ROUTER_PORT).
#
#   docker compose -f docker-compose.yml -f docker-compose.host.yml up
#
# SC_ROUTER_HOST [127.0.0.1] is the address the router listens on, SC_VIZ_HOST [127.0.0.1] the
# viewers' (0.0.0.0 or the LAN address for a headset). The published ports of
# docker-compose.yml do not apply with host networking.

x-host: &host
  network_mode: host
  build:
    context: .
    network: host
  environment:
    SC_CONNECT: tcp/127.0.0.1:${SC_ROUTER_PORT:-7447}
    SC_LISTEN: tcp/127.0.0.1:0

services:
  router:
    network_mode: host
    command: ["--listen", "tcp/${SC_ROUTER_HOST:-127.0.0.1}:${SC_ROUTER_PORT:-7447}"]
  robot_sim: *host
  inference: *host
  arbiter: *host
  input: *host
  viz_bridge:
    <<: *host
    command: ["sc-service", "viz_bridge", "--host", "${SC_VIZ_HOST:-127.0.0.1}", "--state-dir", "/data/viz",
              "--foxglove-port", "${SC_FOXGLOVE_PORT:-8765}", "--https-port", "${SC_HTTPS_PORT:-8443}"]
  recorder: *host
  study: *host
