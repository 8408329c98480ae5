# A full rig in containers: `docker compose up`. robot_sim listens on 7447 inside the compose
# network and every other service connects to it (zenoh peers then find each other).
# The `study` container runs the demo's trials against the live services and exits.
# For a real rig, drop robot_sim for the robot's bridge and run input with --source gamepad
# on the machine that has the controller (see README "Deploy").
x-rig: &rig
  build: .
  image: shared-control-rig:latest
  environment: &env
    SC_RIG: ${SC_RIG:-demo}
    SC_CONNECT: tcp/robot_sim:7447
  stop_grace_period: 5s
  restart: "no"

services:
  robot_sim:
    <<: *rig
    command: ["python", "-m", "services.robot_sim", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      SC_RIG: ${SC_RIG:-demo}
    ports: ["7447:7447"]

  inference:
    <<: *rig
    command: ["python", "-m", "services.inference"]
    depends_on: [robot_sim]

  arbiter:
    <<: *rig
    command: ["python", "-m", "services.arbiter"]
    depends_on: [robot_sim]

  input:
    <<: *rig
    command: ["python", "-m", "services.input", "--source", "simulated", "--seed", "0"]
    depends_on: [robot_sim]

  viz_bridge:
    <<: *rig
    command: ["python", "-m", "services.viz_bridge"]
    depends_on: [robot_sim]

  study:
    <<: *rig
    command: ["python", "-m", "rig", "attach", "--alphas", "0,0.25,0.5,0.99", "--objects", "A,B,C,D"]
    depends_on: [robot_sim, inference, arbiter, input]
