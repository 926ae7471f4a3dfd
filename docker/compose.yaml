# The simulated stack as three containers on one network, sharing a ROS domain: the simulator
# (clutch knees), the board emulator and the controller, the two last linked over CAN (python-can
# udp_multicast on the compose network, as a CAN bus links them on the robot).
#
#   docker compose -f docker/compose.yaml up --build
#
# The controller starts disarmed (both clutches engaged, docs/board-protocol.md): arm it with
# /controller/arm (std_srvs/Trigger); it walks from the next landing. Until then the walker takes
# its steps with both knees locked.
name: kneed-walker

x-stack: &stack
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: kneed-walker
  environment:
    ROS_DOMAIN_ID: "42"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
  networks: [walker]

services:
  sim:
    <<: *stack
    command: ["kw_sim_node", "--ros-args", "-p", "knee_mode:=clutch"]
  emulator:
    <<: *stack
    command: ["kw_board_emulator", "--ros-args", "-p", "link:=can", "-p", "can_interface:=udp_multicast",
              "-p", "can_channel:=239.74.163.2"]
    depends_on: [sim]
  controller:
    <<: *stack
    command: ["kw_controller_node", "--ros-args", "-p", "board:=can", "-p", "can_interface:=udp_multicast",
              "-p", "can_channel:=239.74.163.2"]
    depends_on: [emulator]

networks:
  walker: {}
