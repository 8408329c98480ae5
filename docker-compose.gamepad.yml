# The operator on a real PlayStation pad (DualShock 4 or DualSense, USB or Bluetooth) on the
# machine that runs the containers, instead of the simulated operator:
#
#   SC_INPUT_GID=$(stat -c %g /dev/input/event0) SC_SURVEY=terminal \
#     docker compose -f docker-compose.yml -f docker-compose.override.yml -f docker-compose.gamepad.yml up -d
#   SC_SURVEY=terminal docker compose run --rm study     # the participant answers the surveys here
#
# The host's /dev/input is passed through (bind mount plus a device-cgroup rule for input
# devices, major 13), so the input service finds the pad by name and finds it again when it
# reconnects under another event node. SC_INPUT_GID: the group that owns /dev/input/event*
# on the host (input devices are root:input 0660), added to the container's user. Pick a device
# or mapping with SC_INPUT_ARGS (e.g. "--device /dev/input/event5 --mapping dualsense"). Keep
# SC_LOCKSTEP unset: lockstep is for the simulated operator only.
services:
  input:
    command: ["sc-service", "input", "--source", "gamepad"]
    volumes: ["/dev/input:/dev/input"]
    device_cgroup_rules: ["c 13:* rmw"]
    group_add: ["${SC_INPUT_GID:?set SC_INPUT_GID to the group of the pad's /dev/input/event* node (stat -c %g)}"]
