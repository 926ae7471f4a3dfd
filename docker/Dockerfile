# The kneed walker stack in a container: Debian 12 with Python 3.11, and exactly what
# scripts/setup installs (requirements.txt, pinned): the image runs the same setup script.
#
#   docker build -f docker/Dockerfile -t kneed-walker .
#   docker run --rm -it kneed-walker kw_topic list
FROM python:3.11-slim-bookworm

# Build tools for kw_msgs and tf2_msgs (cmake, g++), iproute2 and socat for the serial and CAN links.
RUN apt-get update \
    && apt-get install -y --no-install-recommends cmake g++ make iproute2 socat \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/kneed_walker
# The pins first, so that the layer with the packages is rebuilt only when they change.
COPY requirements.txt requirements.in ./
COPY scripts/ scripts/
COPY msgs/ msgs/
COPY fallback_msgs/ fallback_msgs/
COPY kw_walker/ kw_walker/
COPY kw_contract/ kw_contract/
COPY kw_sim_node/ kw_sim_node/
COPY kw_controller_node/ kw_controller_node/
COPY kw_mocap_node/ kw_mocap_node/
COPY ros2_ws/src/ ros2_ws/src/
RUN PYTHON=python3.11 scripts/setup

# Inside the container the stack talks to the other containers of its network, not only to
# itself: discovery on the subnet (compose gives each stack its own network).
ENV ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
ENTRYPOINT ["scripts/kw"]
CMD ["kw_topic", "list", "-t"]
