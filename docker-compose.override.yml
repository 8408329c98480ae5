# The published ports of the bridge-network rig. `docker compose up` reads this file after
# docker-compose.yml on its own (no -f); with -f, name it yourself. Not with
# docker-compose.host.yml: with host networking there is nothing to publish (and compose
# refuses port bindings there), so that file is used instead of this one.
#
# SC_PUBLISH_HOST [127.0.0.1] is the host address they are published on: 0.0.0.0 (or the LAN
# address) for single services on other machines and for a headset.
services:
  router:
    ports: ["${SC_PUBLISH_HOST:-127.0.0.1}:${SC_ROUTER_PORT:-7447}:${SC_ROUTER_PORT:-7447}"]
  viz_bridge:
    ports:
      - "${SC_PUBLISH_HOST:-127.0.0.1}:${SC_FOXGLOVE_PORT:-8765}:${SC_FOXGLOVE_PORT:-8765}"
      - "${SC_PUBLISH_HOST:-127.0.0.1}:${SC_HTTPS_PORT:-8443}:${SC_HTTPS_PORT:-8443}"
